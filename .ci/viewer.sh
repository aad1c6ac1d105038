#!/usr/bin/env bash
# The viewer's browser side for CI: Debian's Chromium (installed when missing), the npm lock
# file's packages in viewer/node_modules (three.js, esbuild, playwright-core), and a check that
# the committed bundle viewer/assets/three.js is exactly what that lock file builds.
set -euo pipefail
cd "$(dirname "$0")/../viewer"

if [ ! -x "${CFM_CHROMIUM:-/usr/bin/chromium}" ]; then
  echo "chromium not found: installing Debian's package"
  apt-get install -y --no-install-recommends chromium >/dev/null ||
    { apt-get update >/dev/null && apt-get install -y --no-install-recommends chromium >/dev/null; }
fi
"${CFM_CHROMIUM:-/usr/bin/chromium}" --version 2>/dev/null | grep -v '^\[' || true

npm ci --no-audit --no-fund
committed=$(mktemp)
cp assets/three.js "$committed"
npm run --silent build
if ! cmp -s assets/three.js "$committed"; then
  cp "$committed" assets/three.js
  echo "viewer/assets/three.js differs from what package-lock.json builds:" \
    "run 'npm ci && npm run build' in viewer/ and commit the result"
  exit 1
fi
rm -f "$committed"
echo "viewer/assets/three.js is the lock file's build ($(wc -c <assets/three.js) bytes)"
