"""Downloads are written in child processes (service/exports.py): the API process that serves
a glTF, a BVH and an npz has loaded none of the writers (nor scipy's rotations, nor the body
mesh), and a writer missing from the build is a 404 problem."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from models.settings import PROJECT_ROOT
from service.exports import WRITERS, Exporter
from service.problems import ProblemError

CHILD = """
import sys, anyio
from service.exports import Exporter
motion = open(sys.argv[1], "rb").read()
ex = Exporter(1)
glb = anyio.run(lambda: ex.write("glb", motion, markers=True))
bvh = anyio.run(lambda: ex.write("bvh", motion))
npz = anyio.run(lambda: ex.write("npz", motion))
assert glb[:4] == b"glTF" and bvh.startswith("HIERARCHY") and npz[:2] == b"PK", "outputs"
loaded = [m for m in ("models.gltf", "models.export", "models.amass", "models.body.mesh",
                      "scipy.spatial", "torch") if m in sys.modules]
print(loaded)
"""


def test_the_api_process_writes_downloads_without_loading_the_writers(tmp_path):
    from models.body.model import load_body
    from models.settings import get_settings
    from models.skeleton import PARENTS
    from tests.models.test_gltf import _public, make_motion  # skips without the body data

    made = make_motion(load_body(get_settings().body_dir))
    motion = _public(made) | {"parents": list(PARENTS), "offsets": made["_offsets"].tolist()}
    path = tmp_path / "motion.json"
    path.write_text(json.dumps(motion))
    out = subprocess.run(
        [sys.executable, "-c", CHILD, str(path)],
        cwd=PROJECT_ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_a_writer_missing_from_the_build_is_a_404(monkeypatch):
    monkeypatch.setitem(WRITERS, "bvh", ("models.no_such_writer", "write", "BVH"))
    with pytest.raises(ProblemError) as e:
        Exporter(1).check("bvh")
    assert e.value.status == 404 and e.value.code == "writer_unavailable"
    Exporter(1).check("glb")  # installed: no problem
