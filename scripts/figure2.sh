#!/usr/bin/env bash
# Paper Figure 2 at a budget this machine runs: TD3 and TD3 + DH on parking-v0, the critic's
# value of PAIRS replayed (s, a, g) pairs against their Monte-Carlo return under the current
# policy, every epoch.  HORIZON -1 (default) rolls each return out until gamma^H < 1e-3, the
# infinite-horizon value the critic learns (about 690 steps at gamma 0.99); 0 stops at the
# episode length T, which misses a gamma^T tail.  Seed 0's runs are named td3-<correction>,
# other seeds' td3-<correction>-s<seed>; the figure averages the seeds of each correction and
# figure2.md lists the final values and gaps.
# Usage: [PAIRS=20] [HORIZON=-1] [SEEDS=0] [CORRECTIONS="her decayed"] [RUNS=runs/figure2-h-1]
#        [OUT=results/figure2] [PLOT=1] bash scripts/figure2.sh [EPOCHS] [extra dher train flags...]
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install.sh
epochs=${1:-20}; shift || true
pairs=${PAIRS:-20}
horizon=${HORIZON:--1}
runs=${RUNS:-runs/figure2-h$horizon}
out=${OUT:-results/figure2}
mkdir -p "$out" "$runs"
for seed in ${SEEDS:-0}; do
  suffix=$([ "$seed" = 0 ] && echo "" || echo "-s$seed")
  for corr in ${CORRECTIONS:-her decayed}; do
    run="$runs/td3-$corr$suffix"
    .venv/bin/dher train --env-id parking-v0 --algo td3 --correction "$corr" --epochs "$epochs" --n-cycles 10 \
      --n-workers 1 --diagnostic-pairs "$pairs" --diagnostic-horizon "$horizon" --seed "$seed" --run-dir "$run" \
      --progress false "$@"
    cp "$run/progress.csv" "$out/td3-$corr$suffix.csv"
  done
done
if [ "${PLOT:-1}" = 1 ]; then
  # every seed in this folder, so that seeds run by separate calls end up in one figure
  shopt -s nullglob
  dirs=()
  for corr in ${CORRECTIONS:-her decayed}; do
    for run in "$runs/td3-$corr" "$runs/td3-$corr"-s*; do
      [ -f "$run/progress.csv" ] && dirs+=("$run")
    done
  done
  .venv/bin/python -m dher.plots figure2 "${dirs[@]}" --out "$out/figure2.png"
  .venv/bin/python -m dher.plots figure2-table "${dirs[@]}" --out "$out/figure2.md"
fi
