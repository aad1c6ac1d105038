#!/usr/bin/env bash
# The contract run: starts `cfm serve` on a loopback port and runs schemathesis (`st`, from
# PyPI) with every check against the document it serves. Usage:
#   openapi/contract.sh [path/to/cfm] [extra st arguments...]
# Needs `st` on PATH (pip install schemathesis).
set -euo pipefail
cd "$(dirname "$0")/.."
bin=${1:-target/debug/cfm}
shift || true
port=${CFM_CONTRACT_PORT:-18931}
"$bin" serve --addr "127.0.0.1:$port" --warm-up false --deadline 20 &
pid=$!
trap 'kill "$pid" 2>/dev/null || true' EXIT
for _ in $(seq 1 100); do
  curl -fs "http://127.0.0.1:$port/healthz" >/dev/null 2>&1 && break
  sleep 0.1
done
st --config-file openapi/schemathesis.toml run "http://127.0.0.1:$port/openapi.json" \
  --checks all \
  --max-examples "${CFM_CONTRACT_EXAMPLES:-50}" \
  "$@"
