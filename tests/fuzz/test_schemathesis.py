"""schemathesis against the running service's OpenAPI schema, with API keys on: every phase
(examples, coverage, fuzzing, stateful through the links: scene -> scene routes and jobs,
job -> status / events / cancel / results), every check; at least 1,000 cases; no failure
(no 5xx, every status documented, every response matching its schema).

The service is `goalmotion serve` in the embedded mode with the stub pipeline (a real
scene, real validation, sampler steps of 5 ms). A scene and a succeeded job of the fuzzing key
are made first and named in the run's `[parameters]`, so the job and scene routes are reached
with ids that exist, not only with ones that 404. Settings: tests/fuzz/schemathesis.toml.
"""

from __future__ import annotations

import re
import subprocess
import sys
import time
from pathlib import Path

import httpx

from service.auth import new_key
from tests.service.conftest import GOAL, START, STUB

HERE = Path(__file__).parent
MIN_CASES = 1000


def test_schemathesis_finds_no_failure(goalmotion, room_file, tmp_path):
    exe = Path(sys.executable).with_name("schemathesis")
    assert exe.exists(), "schemathesis is a dev dependency: scripts/bootstrap.sh installs it"
    key, other = new_key(), new_key()
    env = {
        "GOALMOTION_API_KEYS": f"fuzz={key},other={other}",
        "GOALMOTION_PIPELINE_LOADER": STUB,
        "GOALMOTION_SCENE_CACHE_DIR": str(tmp_path / "cache"),
        "GOALMOTION_UPLOAD_DIR": str(tmp_path / "uploads"),
        "GOALMOTION_MAX_UPLOADS_PER_HOUR": "100000",  # the limits have tests of their own
        "GOALMOTION_MAX_JOBS_IN_FLIGHT": "1000",
    }
    log = tmp_path / "serve.log"
    with goalmotion.serve(env=env, log=log) as url:
        auth = {"Authorization": f"Bearer {key}"}
        path, up = room_file
        with open(path, "rb") as f:
            scene = httpx.post(
                f"{url}/v1/scenes",
                files={"file": (path.name, f)},
                data={"up_axis": up},
                headers=auth,
            ).json()["id"]
        while httpx.get(f"{url}/v1/scenes/{scene}", headers=auth).json()["status"] == "processing":
            time.sleep(0.1)
        body = {
            "scene_id": scene,
            "task": "reach",
            "start": {"position": START, "facing_deg": 0},
            "goals": [{"joint": "right_wrist", "position": GOAL}],
        }
        job = httpx.post(f"{url}/v1/jobs", json=body, headers=auth).json()["id"]
        while httpx.get(f"{url}/v1/jobs/{job}", headers=auth).json()["status"] != "succeeded":
            time.sleep(0.1)

        config = tmp_path / "schemathesis.toml"
        config.write_text(
            (HERE / "schemathesis.toml").read_text()
            + f'\n[parameters]\n"path.job_id" = "{job}"\n"path.scene_id" = "{scene}"\n'
        )
        proc = subprocess.run(
            [
                str(exe),
                "--config-file",
                str(config),
                "run",
                f"{url}/openapi.json",
                "--header",
                f"Authorization: Bearer {key}",
                "--checks",
                "all",
                "--max-examples",
                "30",
                "--workers",
                "2",
                "--seed",
                "20261216",
                "--request-timeout",
                "30",
            ],
            capture_output=True,
            text=True,
            timeout=600,
        )
        out = proc.stdout + proc.stderr
        assert proc.returncode == 0, out[-6000:]
        cases = int(re.search(r"(\d+) generated", out).group(1))
        assert cases >= MIN_CASES, out[-3000:]
        for phase in ("Examples", "Coverage", "Fuzzing", "Stateful"):
            assert re.search(rf"✅\s+{phase}", out), (phase, out[-3000:])
        assert httpx.get(f"{url}/healthz").status_code == 200
        print(f"\nschemathesis: {cases} cases, every phase and check passed")
    text = log.read_text()  # INFO: no 500s, no keys, no paths of the server's files
    assert "unhandled error" not in text
    assert key not in text and other not in text and str(tmp_path) not in text
