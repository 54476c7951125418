#!/usr/bin/env bash
# The main job. Until the HTTP service lands this builds the motion dataset (cached) and
# prints its data card.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/bootstrap.sh
exec .venv/bin/goalmotion data build "$@"
