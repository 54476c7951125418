"""libigl's trees are let go before the interpreter exits: no nanobind leak report on stderr."""

from __future__ import annotations

import subprocess
import sys
import textwrap

from models.settings import PROJECT_ROOT

# a scene-like owner kept alive to the end in a reference cycle frozen out of the collector,
# as `goalmotion generate` keeps its scene; both kinds of tree built and queried
SCRIPT = textwrap.dedent(
    """
    import gc

    import numpy as np

    from models.scene.config import SceneConfig
    from models.scene.parts import Parts
    from models.scene.sdf import SignedDistance
    from models.scene.surfaces import Surfaces
    from models.scene.walkable import Floor

    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=np.float64)
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], dtype=np.int64)
    surfaces = Surfaces(v, f)
    surfaces.squared_distance(np.zeros((1, 3)))
    kind = np.zeros(len(f), dtype=np.int32)
    parts = Parts(f, kind, np.zeros(1, dtype=np.uint8))
    sd = SignedDistance(v, parts, Floor(-1.0, "implicit", 0.0), SceneConfig())
    sd(np.full((1, 3), 0.2))

    class Holder:
        def __init__(self):
            self.me, self.surfaces, self.sd = self, surfaces, sd

    keep = Holder()
    gc.freeze()
    print("ok")
    """
)


def test_a_process_holding_trees_to_the_end_exits_without_a_leak_report():
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT], cwd=PROJECT_ROOT, capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == "ok"
    assert "leaked" not in out.stderr, out.stderr
