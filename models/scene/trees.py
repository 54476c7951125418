"""libigl's trees dropped before the interpreter exits.

nanobind (libigl's bindings) reports every one of its instances still alive when the
interpreter tears its modules down: "nanobind: leaked 1 instances!" and some fifty lines after
it on stderr, at the end of a `goalmotion generate` whose scene a frame or a cache keeps to the
end. An owner of trees registers itself here when it builds one; at exit, while the bindings
still exist, each live owner's `release_trees()` lets go of them.
"""

from __future__ import annotations

import atexit
import weakref
from typing import Protocol


class TreeOwner(Protocol):
    def release_trees(self) -> None: ...


_OWNERS: weakref.WeakSet[TreeOwner] = weakref.WeakSet()


def track(owner: TreeOwner) -> None:
    """Release `owner`'s trees at exit (held weakly: an owner freed earlier is forgotten)."""
    _OWNERS.add(owner)


@atexit.register
def _release() -> None:
    for owner in list(_OWNERS):
        owner.release_trees()
