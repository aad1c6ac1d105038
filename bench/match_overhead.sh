#!/usr/bin/env bash
# `/match` over HTTP against `cfm match` on the same pair (issue 4's "within 10%").
#
# Usage: bench/match_overhead.sh [CFM_BIN] [SOURCE] [TARGET] [REPEATS]
#   defaults: target/release/cfm, FAUST tr_reg_000.off / tr_reg_012.off from $CFM_DATA_DIR
#   (../shared/data), 3 repeats. Extra flags for both sides: CFM_ARGS (e.g. "--threads 1").
#
# Each repeat, interleaved: (a) the whole `cfm match SOURCE TARGET` process (wall time);
# (b) a fresh `cfm serve` (empty cache, no cache dir) and one multipart `POST /match` with the
# two files (curl's time_total: upload, parse, both eigenbases, matching, JSON answer).
# Both compute everything from scratch; the difference is the HTTP shell.
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
BIN="${1:-$HERE/../target/release/cfm}"
DATA="${CFM_DATA_DIR:-$HERE/../../shared/data}"
SRC="${2:-$DATA/faust/tr_reg_000.off}"
TGT="${3:-$DATA/faust/tr_reg_012.off}"
REPEATS="${4:-3}"
TMP="$(mktemp -d)"
PID=""
cleanup() { [ -n "$PID" ] && kill "$PID" 2>/dev/null || true; rm -rf "$TMP"; }
trap cleanup EXIT
PORT="$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')"
URL="http://127.0.0.1:$PORT"
CLI=(); HTTP=()
for _ in $(seq "$REPEATS"); do
    t0=$(date +%s.%N)
    # shellcheck disable=SC2086
    "$BIN" match "$SRC" "$TGT" ${CFM_ARGS:-} > "$TMP/cli.json"
    t1=$(date +%s.%N)
    CLI+=("$(python3 -c "print($t1 - $t0)")")
    # shellcheck disable=SC2086
    "$BIN" serve --addr "127.0.0.1:$PORT" --deadline 600 ${CFM_ARGS:-} 2>>"$TMP/serve.log" &
    PID=$!
    for _ in $(seq 200); do curl -sf -o /dev/null "$URL/healthz" && break; sleep 0.05; done
    HTTP+=("$(curl -sf -o "$TMP/http.json" -w '%{time_total}' \
        -F "source=@$SRC" -F "target=@$TGT" "$URL/match")")
    kill -TERM "$PID"; wait "$PID" || true; PID=""
done
python3 - "$TMP/cli.json" "$TMP/http.json" "${#CLI[@]}" "${CLI[@]}" "${HTTP[@]}" <<'PY'
import json, statistics, sys
a, b = json.load(open(sys.argv[1])), json.load(open(sys.argv[2]))
n = int(sys.argv[3]); cli = [float(x) for x in sys.argv[4:4 + n]]; http = [float(x) for x in sys.argv[4 + n:]]
same = a["target_to_source"] == b["target_to_source"] and a["source_to_target"] == b["source_to_target"]
print(f"cfm match (process): best {min(cli):.3f} s, median {statistics.median(cli):.3f} s  [{' '.join(f'{x:.3f}' for x in cli)}]")
print(f"POST /match (multipart, cold server): best {min(http):.3f} s, median {statistics.median(http):.3f} s  [{' '.join(f'{x:.3f}' for x in http)}]")
print("stages (last run): cli", {k: round(v, 3) for k, v in a["seconds"].items()})
print("                   http", {k: round(v, 3) for k, v in b["seconds"].items()})
print(f"HTTP / CLI: {min(http)/min(cli):.3f} (best), {statistics.median(http)/statistics.median(cli):.3f} (median); identical point maps: {same}")
PY
