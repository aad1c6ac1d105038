#!/usr/bin/env bash
# Side-by-side benchmark: cfm's Laplacian eigensolver vs scipy's eigsh (shift-invert).
#
# Usage:
#   bench/compare_spectrum.sh [CFM_BIN] [--repeat N] [--big MESH.off] [--json OUT] [--scipy-only]
#
#   CFM_BIN       cfm binary (default: target/release/cfm, relative to the repo root)
#   --repeat N    timed eigsh calls per case on the scipy side (best is reported; default 1)
#   --big MESH    also run MESH at k=100 (e.g. OUT_DIR/big_sphere.off from make_big_mesh.py)
#   --json OUT    also write all raw results (both sides, every case) as JSON
#   --scipy-only  do not run cfm (table shows scipy only; exit 0)
#
# Environment:
#   CFM_BENCH_VENV  venv made by bench/setup_venv.sh (default: VENV below; created if absent)
#   CFM_BENCH_DATA  data folder with faust/ and tosca/ (default ../shared/data next to the
#                   repo if present, else the fallback DATA below)
#
# Cases: faust/tr_reg_000.off k=100, faust/tr_reg_000.off k=200, tosca/horse0.off k=100.
# For each case it runs `CFM_BIN spectrum MESH --k K --threads 1` (JSON on stdout with
# seconds.total, seconds.eigensolve, eigenvalues; the process wall time is measured here)
# and `scipy_eigsh.py MESH --k K --threads 1`, then prints one table row.
# Exit status: 0 ok; 2 cfm binary missing or a cfm run failed; 1 other errors.
set -uo pipefail

HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
REPO="$(cd "$HERE/.." && pwd)"

CFM=""
REPEAT=1
BIG=""
JSON_OUT=""
SCIPY_ONLY=0
while [ $# -gt 0 ]; do
    case "$1" in
        --repeat) REPEAT="$2"; shift 2 ;;
        --big) BIG="$2"; shift 2 ;;
        --json) JSON_OUT="$2"; shift 2 ;;
        --scipy-only) SCIPY_ONLY=1; shift ;;
        -h|--help) sed -n '2,25p' "${BASH_SOURCE[0]}"; exit 0 ;;
        -*) echo "unknown option: $1" >&2; exit 1 ;;
        *) CFM="$1"; shift ;;
    esac
done
CFM="${CFM:-$REPO/target/release/cfm}"
case "$CFM" in
    /*) ;;
    */*) [ -e "$CFM" ] || CFM="$REPO/$CFM" ;;
    *) CFM="$(command -v "$CFM" || echo "$CFM")" ;;
esac

if [ -n "${CFM_BENCH_DATA:-}" ]; then
    DATA="$CFM_BENCH_DATA"
elif [ -d "$REPO/../shared/data/faust" ]; then
    DATA="$(cd "$REPO/../shared/data" && pwd)"
else
    echo "error: no data folder (set CFM_BENCH_DATA, or place it at ../shared/data)" >&2
    exit 1
fi

VENV="${CFM_BENCH_VENV:-/tmp/cfm-bench-venv}"
PY="$VENV/bin/python"
if [ ! -x "$PY" ]; then
    echo "setting up the Python venv ($VENV) ..." >&2
    bash "$HERE/setup_venv.sh" >&2 || { echo "error: venv setup failed" >&2; exit 1; }
fi

CFM_OK=1
if [ "$SCIPY_ONLY" = 1 ]; then
    CFM_OK=0
elif [ ! -x "$CFM" ]; then
    CFM_OK=0
    {
        echo "============================================================"
        echo "cfm binary not found or not executable: $CFM"
        echo "build it with:  cargo build --release   (in $REPO)"
        echo "or pass its path:  bench/compare_spectrum.sh path/to/cfm"
        echo "running the scipy side only; cfm columns will show 'missing'."
        echo "============================================================"
    } >&2
fi

CASES=("$DATA/faust/tr_reg_000.off:100" "$DATA/faust/tr_reg_000.off:200" "$DATA/tosca/horse0.off:100")
[ -n "$BIG" ] && CASES+=("$BIG:100")

WORK="$(mktemp -d "${TMPDIR:-/tmp}/cfm-compare.XXXXXX")"
trap 'rm -rf "$WORK"' EXIT
MANIFEST="$WORK/manifest.tsv"
: > "$MANIFEST"

i=0
for case in "${CASES[@]}"; do
    mesh="${case%:*}"
    k="${case##*:}"
    i=$((i + 1))
    if [ ! -f "$mesh" ]; then
        echo "error: mesh not found: $mesh" >&2
        exit 1
    fi
    cfm_rc=skipped
    wall=""
    if [ "$CFM_OK" = 1 ]; then
        echo "[$i/${#CASES[@]}] cfm spectrum $(basename "$mesh") --k $k --threads 1 (best of $REPEAT)" >&2
        # Same number of repeats as the scipy side; keep the run with the smallest wall time.
        for rep in $(seq "$REPEAT"); do
            t0=$(date +%s.%N)
            "$CFM" spectrum "$mesh" --k "$k" --threads 1 > "$WORK/cfm_try.json" 2> "$WORK/cfm_$i.err"
            cfm_rc=$?
            t1=$(date +%s.%N)
            w=$("$PY" -c "import sys; print(float(sys.argv[2]) - float(sys.argv[1]))" "$t0" "$t1")
            [ "$cfm_rc" = 0 ] || break
            if [ -z "$wall" ] || "$PY" -c "import sys; sys.exit(0 if float(sys.argv[1]) < float(sys.argv[2]) else 1)" "$w" "$wall"; then
                wall=$w
                cp "$WORK/cfm_try.json" "$WORK/cfm_$i.json"
            fi
        done
        if [ "$cfm_rc" != 0 ]; then
            echo "  cfm exited with status $cfm_rc; stderr:" >&2
            sed -n '1,20p' "$WORK/cfm_$i.err" | sed 's/^/    /' >&2
        fi
    fi
    echo "[$i/${#CASES[@]}] scipy eigsh $(basename "$mesh") --k $k --threads 1 --repeat $REPEAT" >&2
    if ! "$PY" "$HERE/scipy_eigsh.py" "$mesh" --k "$k" --threads 1 --repeat "$REPEAT" \
            --all-eigenvalues --quiet --json "$WORK/scipy_$i.json"; then
        echo "error: scipy_eigsh.py failed on $mesh k=$k" >&2
        exit 1
    fi
    printf '%s\t%s\t%s\t%s\t%s\t%s\n' "$mesh" "$k" "$WORK/scipy_$i.json" "$WORK/cfm_$i.json" \
        "$cfm_rc" "$wall" >> "$MANIFEST"
done

"$PY" - "$MANIFEST" "$JSON_OUT" "$CFM" <<'PY'
import json, os, sys

manifest, json_out, cfm_bin = sys.argv[1], sys.argv[2], sys.argv[3]
rows, raw, failed = [], [], False


def fmt(x, spec):
    return format(x, spec) if isinstance(x, (int, float)) else str(x)


for line in open(manifest):
    mesh, k, scipy_json, cfm_json, cfm_rc, wall = line.rstrip("\n").split("\t")
    k = int(k)
    s = json.load(open(scipy_json))[0]
    rec = {"mesh": mesh, "k": k, "scipy": s, "cfm": None}
    cfm_eig = cfm_wall = diff = ratio = "missing" if cfm_rc == "skipped" else "error"
    if cfm_rc == "0":
        try:
            c = json.load(open(cfm_json))
            cfm_eig = float(c["seconds"]["eigensolve"])
            cfm_total = float(c["seconds"]["total"])
            cfm_wall = float(wall)
            ev_c = [float(x) for x in c["eigenvalues"]]
            ev_s = s["eigenvalues"]
            m = min(k, len(ev_c), len(ev_s))
            if len(ev_c) < k:
                print(f"warning: cfm returned {len(ev_c)} eigenvalues for k={k}", file=sys.stderr)
            diff = max((abs(ev_c[i] - ev_s[i]) / abs(ev_s[i]) for i in range(1, m)), default=0.0)
            ratio = s["seconds"]["eigsh_best"] / cfm_eig if cfm_eig > 0 else float("inf")
            rec["cfm"] = {"seconds": c["seconds"], "process_wall_seconds": cfm_wall,
                          "seconds_total_reported": cfm_total, "eigenvalues": ev_c,
                          "max_relative_eigenvalue_difference": diff}
        except (OSError, ValueError, KeyError, TypeError) as e:
            failed = True
            print(f"error: could not parse cfm output for {mesh} k={k}: {e!r}", file=sys.stderr)
            try:
                print("  stdout began: " + open(cfm_json).read(300).replace("\n", " "), file=sys.stderr)
            except OSError:
                pass
    elif cfm_rc != "skipped":
        failed = True
    raw.append(rec)
    rows.append([os.path.basename(mesh), str(s["n_vertices"]), str(k),
                 fmt(s["seconds"]["eigsh_best"], ".3f"), fmt(cfm_eig, ".3f"), fmt(cfm_wall, ".3f"),
                 fmt(ratio, ".2f"), fmt(diff, ".2e")])

header = ["mesh", "n", "k", "scipy eigsh s", "cfm eigensolve s", "cfm wall s",
          "scipy/cfm", "max rel dλ (1..k-1)"]
widths = [max(len(r[i]) for r in rows + [header]) for i in range(len(header))]
line = lambda r: "  ".join(c.rjust(w) if j else c.ljust(w) for j, (c, w) in enumerate(zip(r, widths)))
print(line(header))
print("  ".join("-" * w for w in widths))
for r in rows:
    print(line(r))
env = raw[0]["scipy"].get("env", {}) if raw else {}
print(f"\nscipy {env.get('scipy')} numpy {env.get('numpy')}, 1 BLAS thread, "
      f"best of {raw[0]['scipy']['repeat'] if raw else '?'}; cfm: {cfm_bin}")
if json_out:
    with open(json_out, "w") as fh:
        json.dump(raw, fh, indent=1)
    print(f"raw results written to {json_out}", file=sys.stderr)
sys.exit(2 if failed else 0)
PY
rc=$?
if [ "$rc" = 0 ] && [ "$CFM_OK" = 0 ] && [ "$SCIPY_ONLY" = 0 ]; then
    rc=2
fi
exit "$rc"
