"""Imports point down only: cli/ and bench/ over service/ and worker/, which meet in jobs/,
all over models/. `models` imports none of the others; `jobs` imports neither side; `worker`
never imports `service`; `service` imports `worker` only in its embedded backend (the worker
threads of `goalmotion serve` without Redis); nothing below cli/ and bench/ imports them. The
API side imports without torch: the request schema, the task table, the validator, the
exports and the app itself.
"""

from __future__ import annotations

import ast
import subprocess
import sys

from models.settings import PROJECT_ROOT

UPPER = {"cli", "bench"}


def _imports(package: str) -> dict[str, set[str]]:
    out = {}
    for path in sorted((PROJECT_ROOT / package).rglob("*.py")):
        names = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
        out[str(path.relative_to(PROJECT_ROOT))] = names
    return out


def test_imports_point_one_way():
    for path, names in _imports("models").items():
        assert not names & {"service", "worker", "jobs", *UPPER}, path
    for path, names in _imports("jobs").items():
        assert not names & {"service", "worker", *UPPER}, path
    for path, names in _imports("worker").items():
        assert not names & {"service", *UPPER}, path
    service = _imports("service")
    for path, names in service.items():
        assert not names & UPPER, path
    assert {p for p, names in service.items() if "worker" in names} == {"service/backend.py"}


def _run_blocked(blocked: str, body: str, timeout: float = 120) -> str:
    """`body` run in a fresh interpreter where importing a module for which the expression
    `blocked` (of `name`) is true raises ImportError; its stdout (the test fails on an error)."""
    code = (
        "import sys\n"
        "class Block:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        f"        if {blocked}:\n"
        "            raise ImportError(name + ' is blocked')\n"
        "sys.meta_path.insert(0, Block())\n"
    ) + body
    out = subprocess.run(
        [sys.executable, "-c", code],
        cwd=PROJECT_ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def test_the_api_side_imports_without_torch_or_trimesh():
    """The API process needs neither: validation and exports are numpy, uploads are parsed in
    child processes (`service.parsing`)."""
    body = (
        "from models.request import JobRequest, Motion\n"
        "from models.tasks import TASKS\n"
        "import service.app, models.validation, models.gltf, models.export, models.amass\n"
        "JobRequest.model_validate({'start': {'position': [0, 0]},\n"
        "    'goals': [{'joint': 'right_wrist', 'position': [0, 1, 1]}]})\n"
        "assert 'torch' not in sys.modules\n"
        "print(len(TASKS))\n"
    )
    assert _run_blocked("name.split('.')[0] in ('torch', 'trimesh')", body) == "4"


def test_the_worker_loads_its_pipeline_without_the_dataset_code():
    """The sampler needs its checkpoints, not the code that builds the training data from
    the mocap (`models.data`, SciPy's rotations and slerp): 0.3-0.6 s of a worker's cold start
    and of every `goalmotion generate`. Blocked here, the worker's modules and the pipeline
    module must still import."""
    blocked = "name == 'models.data' or name.startswith(('models.data.', 'scipy.spatial'))"
    body = "import models.pipeline, worker.worker, jobs.runtime\nprint('ok')\n"
    assert _run_blocked(blocked, body) == "ok"
