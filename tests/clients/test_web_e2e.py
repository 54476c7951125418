"""The web client in a real browser (Debian chromium driven by playwright-core) against a
running service with an API key configured: the page asks for the key (a 401 opens its key
box), the key is typed in, then: upload a mesh (a refused one first), pick the cabinet sample
scene, place the start (drag to aim) and the goal by clicking, drag the goal, see an API error
next to its field, submit, follow progress and the Stage-1 preview, check in the three.js
scene graph that the animation plays and the character's wrist ends near the goal (on top of
the cabinet), download the BVH (fetched with the key). Saves artifacts/web/web_client.png
(the README picture, docs/img/web_client.png, is one of these)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess

import pytest

from service.auth import new_key
from tests.clients.conftest import ROOT, client_service
from tests.gltf_tools import WEB_DIR, require_node_tools

CHROMIUM = os.environ.get("CHROMIUM", "/usr/bin/chromium")
KEY = new_key()


@pytest.fixture(scope="module")
def keyed_service_url(goalmotion, tmp_path_factory, settings):
    env = {"GOALMOTION_API_KEYS": f"web={KEY}"}
    with client_service(goalmotion, tmp_path_factory, settings, "web", **env) as url:
        yield url


def test_browser_end_to_end(keyed_service_url):
    if not (shutil.which("chromium") or os.path.exists(CHROMIUM)):
        pytest.skip("Debian chromium is not installed (apt-get install chromium)")
    require_node_tools()
    out = ROOT / "artifacts" / "web"
    proc = subprocess.run(
        ["node", "tests/e2e.mjs", "--url", keyed_service_url, "--out", str(out), "--key", KEY],
        cwd=WEB_DIR,
        capture_output=True,
        text=True,
        timeout=420,
    )
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    assert lines, f"no result from the browser test:\n{proc.stdout}\n{proc.stderr}"
    result = json.loads(lines[-1])
    print(
        f"\n[web e2e] submit -> first frame {result.get('firstFrameMs')} ms, preview "
        f"{result.get('previewMs')} ms, wrist to goal {result.get('wristToGoal')} m, "
        f"screenshot {result.get('screenshot')}; phases (s) {result.get('phases')}"
    )
    assert not result["failures"], result["failures"]
    assert proc.returncode == 0
    assert result["status"] == "succeeded"
    assert (out / "web_client.png").stat().st_size > 10_000
