#!/usr/bin/env bash
# Accuracy anchors on every pair of the data folder and several permutation seeds: pyFM 1.3.1's
# "standard" and "readme" presets and Discrete Optimization's bijective ZoomOut (see
# bench/anchors.py), each scored by `cfm eval` on the same permuted, rotated, scaled target.
#
#   bench/anchors_all.sh [CFM_BINARY]   (env: CFM_DATA_DIR, OUT, PAIRS, SEEDS, CONFIGS,
#                                        CFM_BENCH_VENV, SFM_DIR)
#
# SFM_DIR is a clone of RobinMagnet/SmoothFunctionalMaps (MIT) outside the repository; its
# DiscreteOpt package goes on PYTHONPATH, pyFM itself comes from the venv (pyfmaps 1.3.1, with
# omegaconf and tqdm). Pairs run smallest first (nv_A + nv_B from pairs.tsv) unless PAIRS is
# set; SEEDS defaults to "1 2". bench/permute_pair.py names its files after the pair only, so
# each seed gets its own folder OUT/seedS: PAIR.{src,tgt}.off, PAIR.truth.txt, PAIR.CONFIG.json
# (the maps), PAIR.CONFIG.eval.json (the scores) and PAIR.anchors.log. Maps and scores are
# cached (delete them to rerun). Everything runs at one thread. Prints one TSV row per
# (pair, seed), also appended to OUT/anchors.tsv: mean geodesic error / sqrt(area of X) of
# each configuration, its seconds, and the DiscreteOp initial map (the K = 20 standard fit
# before ZoomOut) last.
set -euo pipefail
HERE="$(cd "$(dirname "$0")" && pwd)"
CFM="${1:-${CARGO_TARGET_DIR:-$HERE/../target}/release/cfm}"
DATA="${CFM_DATA_DIR:-$HERE/../../shared/data}"
OUT="${OUT:-/tmp/cfm-anchors}"
VENV="${CFM_BENCH_VENV:-/tmp/cfm-bench-venv}"
SFM="${SFM_DIR:-/tmp/sfm}"
PY="$VENV/bin/python"
SEEDS="${SEEDS:-1 2}"
CONFIGS="${CONFIGS:-pyfm_standard,pyfm_readme,discreteop_bij}"
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1 RAYON_NUM_THREADS=1
export PYTHONPATH="$SFM${PYTHONPATH:+:$PYTHONPATH}"
if [ -z "${PAIRS:-}" ]; then
    PAIRS="$(awk -F'\t' 'NR > 1 { print $6 + $7, $1 }' "$DATA/pairs.tsv" | sort -n -k1,1 -k2,2 | cut -d' ' -f2 | tr '\n' ' ')"
fi
mkdir -p "$OUT"
json() { "$PY" -c "import json,sys; d=json.load(open(sys.argv[1])); print(eval(sys.argv[2]))" "$@"; }
nv() { awk -F'\t' -v p="$1" -v c="$2" '$1 == p { print $c }' "$DATA/pairs.tsv"; }
row() { local IFS=$'\t'; echo "$*"; }
head_row="$(row pair seed nX nY pyfm_standard pyfm_readme discreteop_bij std_s rdm_s bij_s bij_init)"
echo "$head_row"
[ -f "$OUT/anchors.tsv" ] || echo "$head_row" > "$OUT/anchors.tsv"
for p in $PAIRS; do
    for seed in $SEEDS; do
        d="$OUT/seed$seed"
        mkdir -p "$d"
        [ -f "$d/$p.truth.txt" ] || "$PY" "$HERE/permute_pair.py" "$DATA" "$p" "$d" --seed "$seed" > /dev/null
        s="$d/$p.src.off"; t="$d/$p.tgt.off"; truth="$d/$p.truth.txt"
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
        r="$(row "$p" "$seed" "$(nv "$p" 6)" "$(nv "$p" 7)" "${mean[0]}" "${mean[1]}" "${mean[2]}" \
            "${secs[0]}" "${secs[1]}" "${secs[2]}" "${mean[3]}")"
        echo "$r"
        echo "$r" >> "$OUT/anchors.tsv"
    done
done
