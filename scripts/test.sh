#!/usr/bin/env bash
# Lint (ruff check + format), type-check (mypy) and run the whole test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/bootstrap.sh
.venv/bin/ruff check .
.venv/bin/ruff format --check .
.venv/bin/mypy
.venv/bin/python scripts/audit.py  # pip-audit + npm audit: fails on a vulnerability with a fix
exec .venv/bin/pytest "$@"
