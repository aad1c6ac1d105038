#!/usr/bin/env bash
# Warm start from the persistent basis store: the first /spectrum after a restart vs a cold
# computation (issue 5's "at least 50x").
#
# Usage: bench/restart_bench.sh [CFM_BIN] [MESH] [K] [RESTARTS]
#   CFM_BIN   default target/release/cfm;  MESH default $CFM_DATA_DIR/faust/tr_reg_000.off
#   K         default 100;                 RESTARTS default 5 (best and median reported)
# Extra `cfm serve` flags can be passed in CFM_SERVE_ARGS (e.g. "--threads 1").
#
# Each server runs on a free port with a fresh temporary cache directory:
#   1. start, upload MESH, POST /spectrum {k}: cold (computed, written to disk);
#   2. RESTARTS times: SIGTERM, start again on the same directory, upload MESH again (the mesh
#      store lives in memory), POST /spectrum {k}: must say "cache": "hit" (the start-up
#      warm-up loaded it from disk already) or "tier" (loaded from disk by this request, e.g.
#      with CFM_SERVE_ARGS="--warm-up false"); anything else fails.
# Times are curl's time_total of the /spectrum request alone (client side, HTTP included).
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
BIN="${1:-$HERE/../target/release/cfm}"
DATA="${CFM_DATA_DIR:-$HERE/../../shared/data}"
MESH="${2:-$DATA/faust/tr_reg_000.off}"
K="${3:-100}"
RESTARTS="${4:-5}"
DIR="$(mktemp -d)"
PORT="$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')"
URL="http://127.0.0.1:$PORT"
PID=""
cleanup() { [ -n "$PID" ] && kill "$PID" 2>/dev/null || true; rm -rf "$DIR"; }
trap cleanup EXIT

start() {
    # shellcheck disable=SC2086
    "$BIN" serve --addr "127.0.0.1:$PORT" --cache-dir "$DIR" ${CFM_SERVE_ARGS:-} 2>>"$DIR/serve.log" &
    PID=$!
    for _ in $(seq 200); do curl -sf -o /dev/null "$URL/healthz" && return 0; sleep 0.05; done
    echo "server did not start" >&2; exit 1
}
stop() { kill -TERM "$PID"; wait "$PID" || true; PID=""; }
upload() {
    curl -sf --data-binary @"$MESH" -H 'content-type: application/octet-stream' "$URL/meshes" \
        | python3 -c 'import json,sys; print(json.load(sys.stdin)["id"])'
}
spectrum() {  # prints "seconds cache"
    curl -sf -o "$DIR/sp.json" -w '%{time_total}' -H 'content-type: application/json' \
        -d "{\"mesh\":\"$1\",\"k\":$K}" "$URL/spectrum"
    python3 -c 'import json,sys; print("", json.load(open(sys.argv[1]))["cache"])' "$DIR/sp.json"
}

start
ID="$(upload)"
read -r COLD CSTAT <<< "$(spectrum "$ID")"
stop
WARM=(); STAT=()
for _ in $(seq "$RESTARTS"); do
    start
    upload > /dev/null
    read -r T S <<< "$(spectrum "$ID")"
    [ "$S" = "tier" ] || [ "$S" = "hit" ] || { echo "restart answer came from '$S', not from disk" >&2; exit 1; }
    WARM+=("$T"); STAT+=("$S")
    stop
done
echo "restart answers: ${STAT[*]}"
python3 - "$COLD" "$CSTAT" "${WARM[@]}" <<'PY'
import statistics, sys
cold, cstat, warm = float(sys.argv[1]), sys.argv[2], [float(x) for x in sys.argv[3:]]
best, med = min(warm), statistics.median(warm)
print(f"cold /spectrum ({cstat}): {cold:.4f} s")
print(f"after restart, {len(warm)} restarts: best {best*1e3:.2f} ms, median {med*1e3:.2f} ms, all " + " ".join(f"{w*1e3:.1f}" for w in warm))
print(f"speed-up: {cold/best:.0f}x (best), {cold/med:.0f}x (median)")
PY
