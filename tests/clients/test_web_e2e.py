"""The web client in a real browser (Debian chromium driven by playwright-core) against a
running service: upload a mesh (a refused one first), pick the cabinet sample scene, place the
start (drag to aim) and the goal by clicking, drag the goal, see an API error next to its field,
submit, follow progress and the Stage-1 preview, and check in the three.js scene graph that the
animation plays and the character's wrist ends near the goal (on top of the cabinet). Saves
artifacts/web/web_client.png (the README picture, docs/img/web_client.png, is one of these)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess

import pytest

from tests.clients.conftest import ROOT
from tests.gltf_tools import WEB_DIR, require_node_tools

CHROMIUM = os.environ.get("CHROMIUM", "/usr/bin/chromium")


def test_browser_end_to_end(service_url):
    if not (shutil.which("chromium") or os.path.exists(CHROMIUM)):
        pytest.skip("Debian chromium is not installed (apt-get install chromium)")
    require_node_tools()
    out = ROOT / "artifacts" / "web"
    proc = subprocess.run(
        ["node", "tests/e2e.mjs", "--url", service_url, "--out", str(out)],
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
