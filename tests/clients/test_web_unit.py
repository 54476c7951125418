"""The web client's unit tests (clients/web/tests/*.test.mjs, `node --test`)."""

from __future__ import annotations

import shutil
import subprocess

import pytest

from tests.gltf_tools import WEB_DIR


def test_web_unit_tests():
    if shutil.which("node") is None:
        pytest.skip("node is not installed")
    files = sorted(str(p.relative_to(WEB_DIR)) for p in (WEB_DIR / "tests").glob("*.test.mjs"))
    assert files
    proc = subprocess.run(
        ["node", "--test", *files], cwd=WEB_DIR, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "# fail 0" in proc.stdout
