"""scripts/audit.py decides from pip-audit's and npm audit's JSON (canned here): a known
vulnerability with a fix fails, one without a fix is listed, an unreachable database is NOT
AUDITED (a warning; exit 2 with --require)."""

from __future__ import annotations

import importlib.util
import json
import subprocess

from models.settings import PROJECT_ROOT

spec = importlib.util.spec_from_file_location("audit", PROJECT_ROOT / "scripts" / "audit.py")
audit = importlib.util.module_from_spec(spec)
spec.loader.exec_module(audit)

PIP_OK = {"dependencies": [{"name": "rq", "version": "2.12.0", "vulns": []}]}
PIP_VULN = {
    "dependencies": [
        {"name": "rq", "version": "2.12.0", "vulns": [{"id": "PYSEC-1", "fix_versions": ["2.13"]}]},
        {"name": "numpy", "version": "2.4.6", "vulns": [{"id": "GHSA-2", "fix_versions": []}]},
    ]
}
PIP_UNKNOWN = {
    "dependencies": [{"name": "rq", "version": "2.12.0", "skip_reason": "not found on PyPI"}]
}
NPM_OK = {"vulnerabilities": {}, "metadata": {"dependencies": {"prod": 1}}}
NPM_VULN = {
    "vulnerabilities": {"three": {"severity": "high", "range": "<0.190", "fixAvailable": True}},
    "metadata": {"dependencies": {"prod": 1}},
}
NPM_DOWN = {"error": {"summary": "audit endpoint returned an error"}}


def _run(monkeypatch, capsys, pip: dict, npm: dict, *args: str) -> tuple[int, str]:
    def fake(cmd, **kw):
        out = pip if "pip-audit" in cmd[0] else npm
        return subprocess.CompletedProcess(cmd, 0, json.dumps(out), "")

    monkeypatch.setattr(audit.subprocess, "run", fake)
    monkeypatch.setattr(audit.sys, "argv", ["audit.py", *args])
    rc = audit.main()
    return rc, capsys.readouterr().out


def test_audit_decisions(monkeypatch, capsys):
    assert _run(monkeypatch, capsys, PIP_OK, NPM_OK)[0] == 0
    rc, out = _run(monkeypatch, capsys, PIP_VULN, NPM_OK)
    assert rc == 1 and "PYSEC-1 (fixed in 2.13)" in out and "GHSA-2 (no fix yet)" in out
    rc, out = _run(monkeypatch, capsys, PIP_OK, NPM_VULN)
    assert rc == 1 and "three (high)" in out
    rc, out = _run(monkeypatch, capsys, PIP_UNKNOWN, NPM_DOWN)
    assert rc == 0 and out.count("NOT AUDITED") == 2
    assert _run(monkeypatch, capsys, PIP_UNKNOWN, NPM_OK, "--require")[0] == 2
