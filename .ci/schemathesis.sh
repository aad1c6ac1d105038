#!/usr/bin/env bash
# Property-based contract test of `cfm serve` with schemathesis, against its own
# /openapi.json.
#
#   .ci/schemathesis.sh BIN [VENV_DIR]
#
# * VENV_DIR (default target/ci-venv, inside the git-ignored target folder) gets a Python venv
#   with the pinned .ci/schemathesis-requirements.txt on first use (PyPI is the only network
#   access; later runs reuse it: a stamp file holds the requirements' hash).
# * BIN is started on a free loopback port with small limits (2 workers, queue 8,
#   --max-vertices 5000, --max-k 120, --deadline 20, 8 MiB bodies); extra flags in
#   $CFM_ST_SERVE_ARGS (word-split).
# * Three small generated meshes are uploaded (a 642-vertex icosphere as OFF, a 512-vertex
#   torus as OBJ and a moved, permuted copy as OFF; bench/synthmesh.py) plus an expendable
#   one for DELETE; .ci/schemathesis_hooks.py makes generated requests use their ids and
#   small basis sizes (see that file).
# * `schemathesis run` with every check (the default; .ci/schemathesis.toml turns one off for
#   one operation, which `--checks all` would override) and every phase (examples, coverage, fuzzing, stateful),
#   at most $CFM_ST_MAX_EXAMPLES (40) examples per operation, seed $CFM_ST_SEED (1), and the
#   whole run cut by `timeout` after $CFM_ST_MAX_TIME seconds (360; the run is then a failure).
#   $CFM_API_KEY, when set, is sent as `Authorization: Bearer KEY` on every request.
#   The contract is the server's own /openapi.json, or the file $CFM_ST_SCHEMA when set
#   (e.g. openapi/openapi.yaml, or a draft of the next contract).
# * The report folder ($CFM_ST_REPORT_DIR, default target/schemathesis-report; emptied first) holds the
#   console output (output.txt), JUnit XML, the NDJSON event stream, a pytest file
#   reproducing the failures, one line per request (calls.jsonl, summarised at the end by
#   operation, generation mode and status) and the server's log. Its path is printed at the end.
#
# Exit status: schemathesis's (non-zero on any failure or error), 124 when the time bound
# cut the run, 2 when the set-up failed. The server is stopped in every case.
set -euo pipefail
cd "$(dirname "$0")/.."

if [ $# -lt 1 ] || [ ! -x "$1" ]; then
  echo "usage: .ci/schemathesis.sh BIN [VENV_DIR]   (BIN: an executable cfm binary)" >&2
  exit 2
fi
bin=$(cd "$(dirname "$1")" && pwd)/$(basename "$1")
venv=${2:-target/ci-venv}
report=${CFM_ST_REPORT_DIR:-target/schemathesis-report}
max_time=${CFM_ST_MAX_TIME:-360}
max_examples=${CFM_ST_MAX_EXAMPLES:-40}
seed=${CFM_ST_SEED:-1}
max_k=120  # at least every default basis size of the contract (100)
t_start=$(date +%s)

# ---- venv
source .ci/venv.sh
ensure_venv "$venv" .ci/schemathesis-requirements.txt
venv=$(cd "$venv" && pwd)
root=$(pwd)
"$venv/bin/schemathesis" --version

# ---- server
rm -rf "$report"
mkdir -p "$report"
report=$(cd "$report" && pwd)
meshes=$report/meshes
mkdir -p "$meshes"
port=$("$venv/bin/python" -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
base=http://127.0.0.1:$port
# shellcheck disable=SC2206
extra=(${CFM_ST_SERVE_ARGS:-})
# The job routes need the NATS backend: a private nats-server with JetStream when the program
# is installed (.ci/run installs it), else those routes are left out of the run.
nats_bin=$(command -v nats-server || echo /usr/sbin/nats-server)
exclude=()
nats_pid=
if [ -x "$nats_bin" ]; then
  nats_port=$("$venv/bin/python" -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
  "$nats_bin" -a 127.0.0.1 -p "$nats_port" -js -sd "$report/nats" >"$report/nats.log" 2>&1 &
  nats_pid=$!
  extra+=(--nats "nats://127.0.0.1:$nats_port" --nats-mesh-bytes 67108864
    --nats-basis-bytes 268435456 --nats-result-bytes 67108864)
  echo "== nats-server on 127.0.0.1:$nats_port"
else
  echo "== no nats-server: /jobs and /results are left out"
  exclude=(--exclude-path-regex '^/(jobs|results)')
fi
echo "== $bin serve on $base"
"$bin" serve --addr "127.0.0.1:$port" --workers 2 --queue 8 --max-vertices 5000 \
  --max-k "$max_k" --deadline 20 --body-limit 8388608 "${extra[@]}" >"$report/server.log" 2>&1 &
server_pid=$!
stop_server() {
  if kill -0 "$server_pid" 2>/dev/null; then
    kill -TERM "$server_pid" 2>/dev/null || true
    for _ in $(seq 50); do kill -0 "$server_pid" 2>/dev/null || break; sleep 0.2; done
    kill -KILL "$server_pid" 2>/dev/null || true
  fi
  wait "$server_pid" 2>/dev/null || true
  if [ -n "$nats_pid" ]; then kill "$nats_pid" 2>/dev/null || true; fi
}
trap stop_server EXIT

# ---- meshes and their ids (Python standard library only)
ids=$(CFM_BASE=$base "$venv/bin/python" - "$meshes" <<'EOF'
import json, os, sys, time, urllib.request
sys.path.insert(0, os.path.join(os.getcwd(), "bench"))
import synthmesh as sm

out = sys.argv[1]
base = os.environ["CFM_BASE"]
key = os.environ.get("CFM_API_KEY")

def call(method, path, data=None, ctype=None):
    req = urllib.request.Request(base + path, data=data, method=method)
    if ctype:
        req.add_header("Content-Type", ctype)
    if key:
        req.add_header("Authorization", f"Bearer {key}")
    with urllib.request.urlopen(req, timeout=30) as r:
        return r.status, r.read()

for _ in range(150):
    try:
        if call("GET", "/readyz")[0] == 200:
            break
    except OSError:
        time.sleep(0.2)
else:
    sys.exit("the server was not ready within 30 s")

v, f = sm.icosphere(3)
tv, tf = sm.torus(32, 16)
mv, mf = sm.moved(tv, tf, 3)
sv, sf = sm.icosphere(1)
files = [("sphere.off", sm.off_text(v, f), "model/off"), ("torus.obj", sm.obj_text(tv, tf), "model/obj"),
         ("torus_moved.off", sm.off_text(mv, mf), "model/off")]
ids, paths = [], []
for name, text, ctype in files:
    p = os.path.join(out, name)
    with open(p, "w") as fh:
        fh.write(text)
    status, body = call("POST", "/meshes", text.encode(), ctype)
    ids.append(json.loads(body)["id"])
    paths.append(p)
spare = os.path.join(out, "spare.off")
with open(spare, "w") as fh:
    fh.write(sm.off_text(sv, sf))
print(",".join(ids), ",".join(paths), spare)
EOF
) || { echo "set-up failed (server log: $report/server.log)" >&2; exit 2; }
read -r CFM_ST_IDS CFM_ST_FILES CFM_ST_SPARE <<<"$ids"
export CFM_ST_IDS CFM_ST_FILES CFM_ST_SPARE CFM_ST_BASE=$base CFM_ST_MAX_K=$max_k
export CFM_ST_CALLS=$report/calls.jsonl
echo "== meshes: $CFM_ST_IDS"

# ---- schemathesis
if [ -n "${CFM_ST_SCHEMA:-}" ]; then
  schema=("$(cd "$(dirname "$CFM_ST_SCHEMA")" && pwd)/$(basename "$CFM_ST_SCHEMA")" --url "$base")
else
  schema=("$base/openapi.json")
fi
auth=()
if [ -n "${CFM_API_KEY:-}" ]; then auth=(-H "Authorization: Bearer $CFM_API_KEY"); fi
echo "== schemathesis run (max $max_examples examples per operation, cut at $max_time s)"
set +e
(
  cd "$report"
  PYTHONPATH=$root/.ci${PYTHONPATH:+:$PYTHONPATH} SCHEMATHESIS_HOOKS=schemathesis_hooks \
    timeout --signal=INT --kill-after=20 "$max_time" \
    "$venv/bin/schemathesis" --config-file "$root/.ci/schemathesis.toml" run "${schema[@]}" \
    --max-examples "$max_examples" --seed "$seed" --workers 2 --continue-on-failure \
    --request-timeout 40 --generation-database none --no-color \
    --suppress-health-check too_slow,filter_too_much,data_too_large \
    --report junit,ndjson,pytest --report-dir "$report" "${auth[@]}" "${exclude[@]}"
) 2>&1 | tee "$report/output.txt"
code=${PIPESTATUS[0]}
set -e
if ! kill -0 "$server_pid" 2>/dev/null; then
  echo "== the server is no longer running (log: $report/server.log)"
  [ "$code" -ne 0 ] || code=1
fi
stop_server
trap - EXIT
if [ -s "$report/calls.jsonl" ]; then
  echo "== answers by operation (generation mode: status x count)"
  "$venv/bin/python" - "$report/calls.jsonl" <<'EOF'
import collections, json, sys
by = collections.defaultdict(collections.Counter)
for line in open(sys.argv[1]):
    c = json.loads(line)
    by[c["op"]][(c["mode"] or "-", c["status"])] += 1
for op in sorted(by):
    cells = "  ".join(f"{m[:3]} {s}x{n}" for (m, s), n in sorted(by[op].items()))
    print(f"  {op:24s} {cells}")
EOF
fi
[ "$code" -ne 124 ] || echo "== the run was cut at $max_time s (CFM_ST_MAX_TIME)"
echo "== schemathesis exit status $code after $(($(date +%s) - t_start)) s"
echo "== full report: $report (output.txt, junit.xml, ndjson, pytest file, server.log)"
exit "$code"
