#!/usr/bin/env bash
# The main job: install (or update) the venv and the web client, then run the service.
# With no REDIS_URL it is the embedded mode (in-process Redis and a worker thread); with
# REDIS_URL it is the API alone and `goalmotion worker` processes do the work.
# Options pass through: scripts/serve.sh --host 0.0.0.0 --port 8000
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/bootstrap.sh
exec .venv/bin/goalmotion serve "$@"
