#!/usr/bin/env bash
# Build the web client (clients/web -> clients/web/dist, served by the service at /).
# npm ci runs when package-lock.json changed; vite build when a source changed. Cheap when
# nothing changed. Without node / npm it says so and leaves the service without its web page
# (the API works regardless).
set -euo pipefail
cd "$(dirname "$0")/../clients/web"
if ! command -v node >/dev/null || ! command -v npm >/dev/null; then
  echo "build_web: node / npm not found: the web client is not built (install Node.js 20+)" >&2
  exit 0
fi
lock=$(sha256sum package-lock.json | cut -c1-16)
if [ ! -f "node_modules/.installed-$lock" ]; then
  nice -n 10 npm ci --no-audit --no-fund --loglevel=error
  rm -f node_modules/.installed-*
  touch "node_modules/.installed-$lock"
fi
src=$( (cat package-lock.json vite.config.js index.html; find src -type f | sort | xargs cat) \
  | sha256sum | cut -c1-16)
if [ ! -f "dist/.built-$src" ]; then
  nice -n 10 npx vite build --logLevel warn
  touch "dist/.built-$src"
fi
