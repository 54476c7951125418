"""A staged scene mesh that is deleted while it is being read is gone, not an error (the
mesh.glb route answers 404 with a reason instead of a 500)."""

from pathlib import Path

from jobs.scenes import load_staged_mesh


class _Vanishing:
    """A blob store whose blob is deleted between `fetch` and the read."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def fetch(self, key: str) -> Path | None:
        return self.path  # it was there when asked; a concurrent DELETE removed it since


def test_a_mesh_deleted_between_lookup_and_read_is_none(tmp_path):
    store = _Vanishing(tmp_path / "gone.npz")
    assert load_staged_mesh(store, "a" * 64) is None  # type: ignore[arg-type]
