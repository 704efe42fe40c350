#!/usr/bin/env bash
# Paper Figure 2 at a budget this machine runs: TD3 and TD3 + DH on parking-v0, the critic's
# value of PAIRS replayed (s, a, g) pairs against their Monte-Carlo return under the current
# policy, every epoch.  HORIZON -1 (default) rolls each return out until gamma^H < 1e-3, the
# infinite-horizon value the critic learns (about 690 steps at gamma 0.99); 0 stops at the
# episode length T, which misses a gamma^T tail.
# Usage: [PAIRS=20] [HORIZON=-1] [CORRECTIONS="her decayed"] [RUNS=runs/figure2-h-1] [OUT=results/figure2]
#        bash scripts/figure2.sh [EPOCHS] [extra dher train flags...]
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install.sh
epochs=${1:-20}; shift || true
pairs=${PAIRS:-20}
horizon=${HORIZON:--1}
runs=${RUNS:-runs/figure2-h$horizon}
out=${OUT:-results/figure2}
mkdir -p "$out" "$runs"
dirs=()
for corr in ${CORRECTIONS:-her decayed}; do
  run="$runs/td3-$corr"
  .venv/bin/dher train --env-id parking-v0 --algo td3 --correction "$corr" --epochs "$epochs" --n-cycles 10 \
    --n-workers 1 --diagnostic-pairs "$pairs" --diagnostic-horizon "$horizon" --seed 0 --run-dir "$run" \
    --progress false "$@"
  cp "$run/progress.csv" "$out/td3-$corr.csv"
  dirs+=("$run")
done
.venv/bin/python -m dher.plots figure2 "${dirs[@]}" --out "$out/figure2.png"
