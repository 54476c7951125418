"""Audit the dependencies for known vulnerabilities: `pip-audit` of the installed Python
packages (the pins of pyproject.toml and what they pull in) and `npm audit --omit=dev` of the
web client.

Exit 1 when a known vulnerability has a fixed release (upgrade the pin); one without a fix is
listed but does not fail. A package the vulnerability database cannot be asked about (no
network, a registry mirror without the advisory endpoints) is reported as NOT AUDITED: a
warning, or exit 2 with `--require` (for a CI that has the network).

    .venv/bin/python scripts/audit.py [--require]
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
VENV_BIN = Path(sys.executable).parent


def pip_audit() -> tuple[list[str], list[str], int, str | None]:
    """(fixable findings, unfixed findings, packages audited, why not all could be)."""
    proc = subprocess.run(
        [
            str(VENV_BIN / "pip-audit"),
            "--skip-editable",
            "--format",
            "json",
            "--progress-spinner",
            "off",
        ],
        capture_output=True,
        text=True,
    )
    try:
        report = json.loads(proc.stdout)
    except json.JSONDecodeError:
        return [], [], 0, f"pip-audit failed: {proc.stderr.strip()[-300:]}"
    fixable, unfixed, audited, skipped = [], [], 0, []
    for dep in report.get("dependencies", []):
        if dep.get("skip_reason"):
            if "editable" not in dep["skip_reason"]:
                skipped.append(dep["name"])
            continue
        audited += 1
        for v in dep.get("vulns", []):
            line = f"{dep['name']} {dep['version']}: {v['id']}"
            if v.get("fix_versions"):
                fixable.append(f"{line} (fixed in {', '.join(v['fix_versions'])})")
            else:
                unfixed.append(f"{line} (no fix yet)")
    why = (
        f"{len(skipped)} of {len(skipped) + audited} packages could not be looked up "
        f"(e.g. {', '.join(skipped[:3])}): the vulnerability service did not know them"
        if skipped
        else None
    )
    return fixable, unfixed, audited, why


def npm_audit() -> tuple[list[str], list[str], int, str | None]:
    web = ROOT / "clients" / "web"
    proc = subprocess.run(
        ["npm", "audit", "--omit=dev", "--json"], cwd=web, capture_output=True, text=True
    )
    try:
        report = json.loads(proc.stdout or "{}")
    except json.JSONDecodeError:
        report = {}
    if "vulnerabilities" not in report:
        err = report.get("error", {}).get("summary") or proc.stderr.strip()[-300:]
        return [], [], 0, f"npm audit could not reach the advisory database: {err}"
    fixable, unfixed = [], []
    for name, v in report["vulnerabilities"].items():
        line = f"{name} ({v.get('severity')}): {v.get('range')}"
        (fixable if v.get("fixAvailable") else unfixed).append(line)
    deps = report.get("metadata", {}).get("dependencies", {})
    return fixable, unfixed, int(deps.get("prod", deps.get("total", 0))), None


def main() -> int:
    require = "--require" in sys.argv[1:]
    fixable_all, not_audited = [], []
    for name, run in (("pip-audit", pip_audit), ("npm audit --omit=dev", npm_audit)):
        fixable, unfixed, audited, why = run()
        print(f"{name}: {audited} packages audited, {len(fixable)} fixable, {len(unfixed)} unfixed")
        for line in fixable:
            print(f"  FIX AVAILABLE  {line}")
        for line in unfixed:
            print(f"  no fix yet     {line}")
        if why:
            print(f"  NOT AUDITED    {why}")
            not_audited.append(name)
        fixable_all += fixable
    if fixable_all:
        print(f"audit: {len(fixable_all)} known vulnerabilities have a fix: upgrade the pins")
        return 1
    if not_audited:
        print(f"audit: WARNING - not audited: {', '.join(not_audited)}")
        return 2 if require else 0
    print("audit: no known vulnerability with a fix")
    return 0


if __name__ == "__main__":
    sys.exit(main())
