#!/usr/bin/env bash
# Side-by-side accuracy and speed of `cfm match` (default pipeline unless CFM_ARGS is set)
# and pyFM 1.3.1 on every pair of the data folder, each target permuted, rotated, scaled.
#
#   bench/match_all.sh [CFM_BINARY]        (env: CFM_DATA_DIR, OUT, CFM_ARGS, PAIRS,
#                                            SKIP_PYFM=1, CFM_BENCH_VENV)
#
# Per pair: bench/permute_pair.py writes OUT/PAIR.{src,tgt}.off and the truth file; then
# `cfm match` (the whole process timed, --threads 2 by default) and `cfm eval`; then pyFM's two
# configurations of bench/pyfm_match.py (one BLAS thread), scored by the same `cfm eval`.
# pyFM results are cached in OUT (delete OUT/*.pyfm.* to rerun). Prints one table row per
# pair: cfm mean/AUC/seconds, pyFM mean of the better configuration, its seconds, and the
# speed ratio pyFM seconds / cfm seconds (README config, the faster pyFM one).
set -euo pipefail
HERE="$(cd "$(dirname "$0")" && pwd)"
CFM="${1:-${CARGO_TARGET_DIR:-$HERE/../target}/release/cfm}"
DATA="${CFM_DATA_DIR:-$HERE/../../shared/data}"
OUT="${OUT:-/tmp/cfm-match-bench}"
VENV="${CFM_BENCH_VENV:-/tmp/cfm-bench-venv}"
PY="$VENV/bin/python"
PAIRS="${PAIRS:-faust_000_012 faust5k_001_021 pyfm_cat_lion tosca_horse0_horse7 tosca_wolf0_wolf1}"
read -r -a EXTRA <<< "${CFM_ARGS:---threads 2}"
mkdir -p "$OUT"
json() { "$PY" -c "import json,sys; d=json.load(open(sys.argv[1])); print(eval(sys.argv[2]))" "$@"; }
printf '%-20s %6s %6s | %7s %6s %7s | %7s %7s %7s %7s | %6s\n' pair nX nY cfm_mean AUC cfm_s \
    pyfm_std pyfm_rdm std_s rdm_s ratio
for p in $PAIRS; do
    [ -f "$OUT/$p.tgt.off" ] || "$PY" "$HERE/permute_pair.py" "$DATA" "$p" "$OUT" > /dev/null
    s="$OUT/$p.src.off"; t="$OUT/$p.tgt.off"; truth="$OUT/$p.truth.txt"
    t0=$(date +%s.%N)
    "$CFM" match "$s" "$t" "${EXTRA[@]}" > "$OUT/$p.cfm.json"
    t1=$(date +%s.%N)
    cs=$(echo "$t1 - $t0" | bc -l)
    "$CFM" eval "$s" "$truth" "$OUT/$p.cfm.json" > "$OUT/$p.cfm.eval.json"
    cm=$(json "$OUT/$p.cfm.eval.json" "d['mean_error']")
    ca=$(json "$OUT/$p.cfm.eval.json" "d['auc']")
    nx=$(json "$OUT/$p.cfm.json" "d['n_source']"); ny=$(json "$OUT/$p.cfm.json" "d['n_target']")
    pm=(); ps=()
    for c in standard readme; do
        if [ -z "${SKIP_PYFM:-}" ] && [ ! -f "$OUT/$p.pyfm.$c.json" ]; then
            OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1 \
                "$PY" "$HERE/pyfm_match.py" "$s" "$t" "$OUT/$p.pyfm.$c.json" --config "$c" > /dev/null 2>&1
        fi
        if [ -f "$OUT/$p.pyfm.$c.json" ]; then
            [ -f "$OUT/$p.pyfm.$c.eval.json" ] || "$CFM" eval "$s" "$truth" "$OUT/$p.pyfm.$c.json" > "$OUT/$p.pyfm.$c.eval.json"
            pm+=("$(json "$OUT/$p.pyfm.$c.eval.json" "round(d['mean_error'],4)")")
            ps+=("$(json "$OUT/$p.pyfm.$c.json" "round(d['seconds']['total'],2)")")
        else
            pm+=(nan); ps+=(nan)
        fi
    done
    ratio=$(echo "${ps[1]} / $cs" | bc -l 2>/dev/null || echo nan)
    printf '%-20s %6s %6s | %7.4f %6.3f %7.2f | %7s %7s %7s %7s | %6.1f\n' "$p" "$nx" "$ny" "$cm" "$ca" "$cs" \
        "${pm[0]}" "${pm[1]}" "${ps[0]}" "${ps[1]}" "$ratio"
done
