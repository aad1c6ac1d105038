#!/usr/bin/env bash
# Interleaved wall-clock rounds of whole `cfm match` processes against pyFM 1.3.1 (README
# configuration, one BLAS thread) on the permuted pairs of bench/permute_pair.py.
#
#   bench/time_match.sh [CFM_BINARY] [ROUNDS]     (env: OUT = folder of the permuted pairs,
#                                                   default D below; CFM_BENCH_VENV; BASE)
#
# Each round: FAUST twice, pyFM on FAUST, cat/lion with and without the orientation retry,
# pyFM on cat/lion, and, when present, gorilla/man with and without the retry and
# faust_012_001k (held-out, from bench/make_heldout.py) with and without it. With BASE set to
# a second cfm binary (e.g. a build of an earlier commit), every cfm run is followed by the
# same run of BASE, labelled "base". With LARGE set to pair names of D (e.g. "tosca_horse0_horse7
# scape_010_055_s1"), each round also times cfm and pyFM on each of them. Prints one line per
# run: label and seconds.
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
# cfm LABEL ARGS...: one timed run of the binary and, with BASE, one of BASE.
cfm() {
    local label=$1; shift
    echo "$label $(t "$B" match "$@")"
    if [ -n "${BASE:-}" ]; then echo "$label base $(t "$BASE" match "$@")"; fi
}
for _ in $(seq "$ROUNDS"); do
    f=("$D/faust_000_012.src.off" "$D/faust_000_012.tgt.off")
    c=("$D/pyfm_cat_lion.src.off" "$D/pyfm_cat_lion.tgt.off")
    g=("$D/nonisometric5k_gorilla01_man05.src.off" "$D/nonisometric5k_gorilla01_man05.tgt.off")
    h=("$D/faust_012_001k.src.off" "$D/faust_012_001k.tgt.off")
    cfm "faust cfm" "${f[@]}"
    cfm "faust cfm" "${f[@]}"
    echo "faust pyfm $(pyfm "${f[@]}")"
    cfm "catlion cfm" "${c[@]}"
    cfm "catlion cfm-noretry" "${c[@]}" --retry-below -1
    echo "catlion pyfm $(pyfm "${c[@]}")"
    if [ -f "${g[1]}" ]; then
        cfm "gorilla cfm" "${g[@]}"
        cfm "gorilla cfm-noretry" "${g[@]}" --retry-below -1
    fi
    if [ -f "${h[1]}" ]; then
        cfm "f012 cfm" "${h[@]}"
        cfm "f012 cfm-noretry" "${h[@]}" --retry-below -1
    fi
    for p in ${LARGE:-}; do
        l=("$D/$p.src.off" "$D/$p.tgt.off")
        cfm "$p cfm" "${l[@]}"
        echo "$p pyfm $(pyfm "${l[@]}")"
    done
done
