#!/usr/bin/env bash
# The accuracy table of bench/MATCH.md on every pair of the data folder and several
# permutation seeds: the default `cfm match` (or CFM_ARGS) beside the accuracy anchors, pyFM
# 1.3.1's "standard" and "readme" presets and Discrete Optimization's bijective ZoomOut (see
# bench/anchors.py), each scored by `cfm eval` on the same permuted, rotated, scaled target.
#
#   bench/anchors_all.sh [CFM_BINARY]   (env: CFM_DATA_DIR, OUT, PAIRS, SEEDS, CONFIGS,
#                                        CFM_ARGS, CFM_TAG, CFM_BENCH_VENV, SFM_DIR)
#
# SFM_DIR is a clone of RobinMagnet/SmoothFunctionalMaps (MIT) outside the repository; its
# DiscreteOpt package goes on PYTHONPATH, pyFM itself comes from the venv (pyfmaps 1.3.1, with
# omegaconf and tqdm). Pairs run smallest first (nv_A + nv_B from pairs.tsv) unless PAIRS is
# set; SEEDS defaults to "1 2". bench/permute_pair.py names its files after the pair only, so
# each seed gets its own folder OUT/seedS: PAIR.{src,tgt}.off, PAIR.truth.txt, PAIR.CONFIG.json
# (the maps), PAIR.CONFIG.eval.json (the scores) and PAIR.anchors.log. Anchor maps and scores
# are cached (delete them to rerun); CONFIGS="" runs no anchor. The cfm map is recomputed
# every time, as PAIR.cfm.json, or PAIR.cfm.CFM_TAG.json with CFM_ARGS (the whole process
# timed), and scored with `cfm eval --target`. The anchors run at one thread. Prints one TSV
# row per (pair, seed), also appended to OUT/anchors.tsv: the cfm map's mean geodesic error /
# sqrt(area of X), orientation score, vertex and area coverage, round-trip share within
# 0.01 sqrt(area of Y), ||C2C1 - I||_F and seconds; then each anchor's mean error and seconds,
# and the DiscreteOp initial map (the K = 20 standard fit before ZoomOut) last.
set -euo pipefail
HERE="$(cd "$(dirname "$0")" && pwd)"
CFM="${1:-${CARGO_TARGET_DIR:-$HERE/../target}/release/cfm}"
DATA="${CFM_DATA_DIR:-$HERE/../../shared/data}"
OUT="${OUT:-/tmp/cfm-anchors}"
VENV="${CFM_BENCH_VENV:-/tmp/cfm-bench-venv}"
SFM="${SFM_DIR:-/tmp/sfm}"
PY="$VENV/bin/python"
SEEDS="${SEEDS:-1 2}"
CONFIGS="${CONFIGS-pyfm_standard,pyfm_readme,discreteop_bij}"
read -r -a CFM_EXTRA <<< "${CFM_ARGS:-}"
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1 RAYON_NUM_THREADS=1
export PYTHONPATH="$SFM${PYTHONPATH:+:$PYTHONPATH}"
if [ -z "${PAIRS:-}" ]; then
    PAIRS="$(awk -F'\t' 'NR > 1 { print $6 + $7, $1 }' "$DATA/pairs.tsv" | sort -n -k1,1 -k2,2 | cut -d' ' -f2 | tr '\n' ' ')"
fi
mkdir -p "$OUT"
json() { "$PY" -c "import json,sys; d=json.load(open(sys.argv[1])); print(eval(sys.argv[2]))" "$@"; }
nv() { awk -F'\t' -v p="$1" -v c="$2" '$1 == p { print $c }' "$DATA/pairs.tsv"; }
row() { local IFS=$'\t'; echo "$*"; }
head_row="$(row pair seed nX nY cfm orientation coverage coverage_area round_trip coupling cfm_s \
    pyfm_standard pyfm_readme discreteop_bij std_s rdm_s bij_s bij_init)"
echo "$head_row"
[ -f "$OUT/anchors.tsv" ] || echo "$head_row" > "$OUT/anchors.tsv"
for p in $PAIRS; do
    for seed in $SEEDS; do
        d="$OUT/seed$seed"
        mkdir -p "$d"
        [ -f "$d/$p.truth.txt" ] || "$PY" "$HERE/permute_pair.py" "$DATA" "$p" "$d" --seed "$seed" > /dev/null
        s="$d/$p.src.off"; t="$d/$p.tgt.off"; truth="$d/$p.truth.txt"
        c="$d/$p.cfm${CFM_TAG:+.$CFM_TAG}"
        t0=$(date +%s.%N)
        "$CFM" match "$s" "$t" "${CFM_EXTRA[@]}" > "$c.json"
        cfm_s=$(echo "$(date +%s.%N) - $t0" | bc -l)
        "$CFM" eval "$s" "$truth" "$c.json" --target "$t" > "$c.eval.json"
        ours=()
        for f in mean_error orientation coverage coverage_area round_trip_within_0_01 coupling_residual; do
            ours+=("$(json "$c.eval.json" "'nan' if d['$f'] is None else round(d['$f'], 4)")")
        done
        ours+=("$(printf '%.1f' "$cfm_s")")
        echo "[$(date '+%F %T')] $p seed $seed: anchors" >&2
        "$PY" "$HERE/anchors.py" "$s" "$t" "$d/$p" --configs "$CONFIGS" >> "$d/$p.anchors.log" 2>&1 \
            || echo "[$(date '+%F %T')] $p seed $seed: anchors.py failed, see $d/$p.anchors.log" >&2
        mean=(); secs=()
        for c in pyfm_standard pyfm_readme discreteop_bij discreteop_bij_init; do
            m="$d/$p.$c.json"
            if [ -f "$m" ]; then
                [ -f "$d/$p.$c.eval.json" ] || "$CFM" eval "$s" "$truth" "$m" > "$d/$p.$c.eval.json"
                mean+=("$(json "$d/$p.$c.eval.json" "round(d['mean_error'], 4)")")
                secs+=("$(json "$m" "round(d['seconds']['total'], 1)")")
            else
                mean+=(nan); secs+=(nan)
            fi
        done
        r="$(row "$p" "$seed" "$(nv "$p" 6)" "$(nv "$p" 7)" "${ours[@]}" "${mean[0]}" "${mean[1]}" "${mean[2]}" \
            "${secs[0]}" "${secs[1]}" "${secs[2]}" "${mean[3]}")"
        echo "$r"
        echo "$r" >> "$OUT/anchors.tsv"
    done
done
