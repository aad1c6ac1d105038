#!/usr/bin/env bash
# Interleaved wall-clock rounds of whole `cfm match` processes against pyFM 1.3.1 (README
# configuration, one BLAS thread) on the permuted pairs of bench/permute_pair.py.
#
#   bench/time_match.sh [CFM_BINARY] [ROUNDS]     (env: OUT = folder of the permuted pairs,
#                                                   default D below; CFM_BENCH_VENV)
#
# Each round: FAUST twice, pyFM on FAUST, cat/lion with and without the orientation retry,
# pyFM on cat/lion, and faust_012_001k (held-out, from bench/make_heldout.py) when present.
# Prints one line per run: label and seconds.
set -euo pipefail
HERE="$(cd "$(dirname "$0")" && pwd)"
B="${1:-${CARGO_TARGET_DIR:-$HERE/../target}/release/cfm}"
ROUNDS="${2:-3}"
D="${OUT:-/tmp/pipe-bench}"
PY="${CFM_BENCH_VENV:-/tmp/cfm-bench-venv}/bin/python"
TMP="$(mktemp -d)"
trap 'rm -rf "$TMP"' EXIT
t() {
    local s; s=$(date +%s.%N)
    "$@" > "$TMP/out" 2>/dev/null
    python3 -c "print(round($(date +%s.%N) - $s, 3))"
}
pyfm() { OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 t "$PY" "$HERE/pyfm_match.py" "$@" "$TMP/pyfm.json" --config readme; }
for _ in $(seq "$ROUNDS"); do
    f=("$D/faust_000_012.src.off" "$D/faust_000_012.tgt.off")
    c=("$D/pyfm_cat_lion.src.off" "$D/pyfm_cat_lion.tgt.off")
    echo "faust cfm $(t "$B" match "${f[@]}")"
    echo "faust cfm $(t "$B" match "${f[@]}")"
    echo "faust pyfm $(pyfm "${f[@]}")"
    echo "catlion cfm $(t "$B" match "${c[@]}")"
    echo "catlion cfm-noretry $(t "$B" match "${c[@]}" --retry-below -1)"
    echo "catlion pyfm $(pyfm "${c[@]}")"
    if [ -f "$D/faust_012_001k.tgt.off" ]; then
        echo "f012 cfm $(t "$B" match "$D/faust_012_001k.src.off" "$D/faust_012_001k.tgt.off")"
    fi
done
