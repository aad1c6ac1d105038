#!/usr/bin/env bash
# Reproduces bench/FIG3.md: the paper's Fig. 3 sweep and the attempts to make CFM pay off.
# Needs the development data (DATA, default ../shared/data); results go to the --out folders
# below, outside the repository.
set -euo pipefail
DATA=${DATA:-$(dirname "$0")/../../shared/data}
cargo build --release --locked
B=${CARGO_TARGET_DIR:-target}/release/cfm
# (a) prototype agreement, the prototype's budget (L-BFGS, 2000 iterations)
$B experiment fig3 --data "$DATA" --pairs faust,wolf --k 40,80,120,200 --sigma 0.05 \
  --methods fm,fmn,cfm-ls,cfm --cfm-max-iter 2000 --out /tmp/fig3-a
# iteration budget: accuracy against iterations
for n in 100 300 1000; do
  $B experiment fig3 --data "$DATA" --pairs faust,wolf --k 80,120,200 --sigma 0.05 \
    --methods cfm-ls,cfm --cfm-max-iter $n --out /tmp/fig3-budget/it$n
done
# (b) blob-width sweep at the chosen budget (300)
$B experiment fig3 --data "$DATA" --pairs faust,wolf --k 40,80,120,200 --sigma 0.025,0.05,0.1 \
  --methods fm,fmn,cfm-ls,cfm --cfm-max-iter 300 --out /tmp/fig3-sweep
# (c) attempts to make the coupling pay off
M=fm,fm-funnel,cfm,cfm-exact,cfm-cont,fm+icp,cfm+icp,fm+bicp,cfm+bicp
$B experiment fig3 --data "$DATA" --pairs wolf,faust --k 40,80,120,200 --sigma 0.05 \
  --methods $M --cfm-max-iter 300 --out /tmp/fig3-c/main
$B experiment fig3 --data "$DATA" --pairs faust5k,catlion --k 40,80,120,200 --sigma 0.05 \
  --methods $M --cfm-max-iter 300 --out /tmp/fig3-c/other
