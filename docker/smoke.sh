#!/usr/bin/env bash
# Runs the container's build and start commands outside Docker, so that a wrong path, flag or
# environment variable in the Dockerfile fails CI (no Docker engine runs here).
#
# * Build: the Dockerfile's `cargo build --release --locked`.
# * Start: the Dockerfile's ENV values, ENTRYPOINT and CMD, read from the Dockerfile itself;
#   only the address (a free local port) and the cache directory (a temporary one) are
#   overridden, as a deployment would.
# * Checks: the HEALTHCHECK command passes, a mesh upload and a /spectrum answer, the cache
#   directory receives the basis, and SIGTERM ends the process with exit code 0.
set -euo pipefail
cd "$(dirname "$0")/.."
dockerfile=Dockerfile

grep -q 'cargo build --release --locked' "$dockerfile"
# Every folder the crate embeds at compile time (include_str!) is copied into the build stage.
for d in $(grep -rhoE 'include_(str|bytes)!\("[^"]+"\)' src | sed -E 's/.*\("([^"]+)"\)/\1/' |
  sed -E 's#^(\.\./)+##' | cut -d/ -f1 | sort -u); do
  grep -E '^COPY ' "$dockerfile" | grep -qE " $d[ /]" ||
    { echo "smoke: the Dockerfile does not copy $d/, which src/ embeds"; exit 1; }
done
cargo build --release --locked

# ENV lines (with continuations) → shell assignments.
envs=$(awk '
  /^ENV / { on = 1; sub(/^ENV /, "") }
  on { line = $0; cont = sub(/\\[[:space:]]*$/, "", line); printf "%s ", line; if (!cont) { on = 0; print "" } }
' "$dockerfile")
json_array() { sed -n "s/^$1 \[\(.*\)\]$/\1/p" "$dockerfile" | tr -d '"' | tr ',' ' '; }
entrypoint=$(json_array ENTRYPOINT)
cmd=$(json_array CMD)
health=$(sed -n 's/^[[:space:]]\+CMD \[\(.*\)\]$/\1/p' "$dockerfile" | tr -d '"' | tr ',' ' ' | head -1)
[ -n "$entrypoint" ] && [ -n "$cmd" ] && [ -n "$health" ] || { echo "smoke: cannot read ENTRYPOINT/CMD/HEALTHCHECK"; exit 1; }
# The image installs the binary at /usr/local/bin/cfm; here it is the fresh build.
bin=target/release/cfm
entrypoint=${entrypoint//\/usr\/local\/bin\/cfm/$bin}
health=${health//\/usr\/local\/bin\/cfm/$bin}

work=$(mktemp -d)
trap 'kill -9 "$pid" 2>/dev/null || true; rm -rf "$work"' EXIT
port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
eval "export $envs"
export CFM_ADDR=127.0.0.1:$port CFM_CACHE_DIR=$work/cache CFM_HEALTHCHECK_URL=http://127.0.0.1:$port/healthz
echo "smoke: $entrypoint $cmd (env: $envs)"
$entrypoint $cmd >"$work/log" 2>&1 &
pid=$!

for _ in $(seq 1 100); do
  if $health >/dev/null 2>&1; then break; fi
  kill -0 "$pid" 2>/dev/null || { echo "smoke: server died"; cat "$work/log"; exit 1; }
  sleep 0.1
done
$health

# An octahedron: upload, then its spectrum.
printf 'OFF\n6 8 0\n1 0 0\n-1 0 0\n0 1 0\n0 -1 0\n0 0 1\n0 0 -1\n3 0 2 4\n3 2 1 4\n3 1 3 4\n3 3 0 4\n3 2 0 5\n3 1 2 5\n3 3 1 5\n3 0 3 5\n' >"$work/octa.off"
up=$(curl -sS --fail-with-body -X POST --data-binary @"$work/octa.off" "http://127.0.0.1:$port/meshes")
id=$(printf '%s' "$up" | sed -n 's/.*"id"[[:space:]]*:[[:space:]]*"\([0-9a-f]*\)".*/\1/p')
[ -n "$id" ] || { echo "smoke: upload answered $up"; exit 1; }
curl -sS --fail-with-body -X POST -H 'Content-Type: application/json' \
  -d "{\"mesh\":\"$id\",\"k\":3}" "http://127.0.0.1:$port/spectrum" | grep -q '"eigenvalues"'
curl -sS --fail-with-body "http://127.0.0.1:$port/" | grep -q '<title>cfm viewer</title>'
ls "$work/cache" | grep -q '\.basis$' || { echo "smoke: no basis written to CFM_CACHE_DIR"; cat "$work/log"; exit 1; }

kill -TERM "$pid"
status=0
wait "$pid" || status=$?
[ "$status" -eq 0 ] || { echo "smoke: exit status $status after SIGTERM"; cat "$work/log"; exit 1; }
# With CFM_LOG_FORMAT=json every log line is a JSON object.
if [ "${CFM_LOG_FORMAT:-}" = json ]; then
  python3 -c 'import json, sys; [json.loads(l) for l in open(sys.argv[1]) if l.strip()]' "$work/log"
fi
echo "smoke: ok (build, start, healthcheck, upload, spectrum, disk cache, SIGTERM → 0)"
