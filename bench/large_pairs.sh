#!/usr/bin/env bash
# Large pairs through proxies: for each subdivided copy of a data pair (bench/permute_pair.py
# --subdivide L), whole `cfm match` processes at full resolution and through proxies of
# several sizes, each scored against the truth and against the full-resolution map.
#
#   bench/large_pairs.sh [CFM_BINARY]   (env: OUT = folder of the permuted pairs, PAIRS =
#                                        pair names as written there, e.g. faust_000_012_s2,
#                                        SIZES = proxy sizes, FULL = 1 to run full resolution,
#                                        ROWS = truth rows scored, default 500)
#
# Prints one TSV row per run: pair, vertices, config (full or the proxy size), wall seconds,
# peak RSS in MB, the map's mean geodesic error / sqrt(area) against the truth, and, when a
# full-resolution map was made, the mean geodesic distance / sqrt(area) between the two maps'
# images on the source (over the same rows). The maps go to OUT/PAIR.CONFIG.json.
set -euo pipefail
HERE="$(cd "$(dirname "$0")" && pwd)"
CFM="${1:-${CARGO_TARGET_DIR:-$HERE/../target}/release/cfm}"
D="${OUT:-/tmp/pipe-bench}"
SIZES="${SIZES:-20000 30000 45000}"
ROWS="${ROWS:-500}"
json() { python3 -c "import json,sys; d=json.load(open(sys.argv[1])); print(eval(sys.argv[2]))" "$@"; }
row() { local IFS=$'\t'; echo "$*"; }
row pair vertices config seconds peak_mb error_vs_truth distance_to_full
for p in ${PAIRS:?set PAIRS}; do
    s="$D/$p.src.off"; t="$D/$p.tgt.off"; truth="$D/$p.truth.txt"
    n=$(head -2 "$s" | tail -1 | cut -d' ' -f1)
    configs=()
    [ "${FULL:-0}" = 1 ] && configs+=(full)
    configs+=($SIZES)
    for c in "${configs[@]}"; do
        if [ "$c" = full ]; then args=(--proxy-above 0); else args=(--proxy-above 1 --proxy-vertices "$c"); fi
        m="$D/$p.$c.json"
        /usr/bin/time -f "%e %M" -o "$D/$p.$c.time" "$CFM" match "$s" "$t" "${args[@]}" > "$m"
        read -r secs kb < "$D/$p.$c.time"
        err=$("$CFM" eval "$s" "$truth" "$m" --rows "$ROWS" | python3 -c "import json,sys; print(round(json.load(sys.stdin)['mean_error'], 4))")
        to_full=-
        if [ "$c" != full ] && [ -f "$D/$p.full.json" ]; then
            # The full-resolution map as the "truth" of the same rows: the distance between
            # the two maps' images.
            python3 - "$D/$p.full.json" "$truth" "$D/$p.fulltruth.txt" <<'PY'
import json, sys
full = json.load(open(sys.argv[1]))["target_to_source"]
rows = [int(l.split()[0]) for l in open(sys.argv[2]) if l.strip()]
with open(sys.argv[3], "w") as f:
    for y in rows:
        f.write(f"{y} {full[y]}\n")
PY
            to_full=$("$CFM" eval "$s" "$D/$p.fulltruth.txt" "$m" --rows "$ROWS" | python3 -c "import json,sys; print(round(json.load(sys.stdin)['mean_error'], 4))")
        fi
        row "$p" "$n" "$c" "$secs" "$((kb / 1024))" "$err" "$to_full"
    done
done
