#!/usr/bin/env bash
# Paper Figure 2 at a budget this machine runs: TD3 and TD3 + DH on parking-v0, value estimate
# (critic) against the Monte-Carlo return of 50 replayed (s, a, g) pairs per epoch.
# Usage: bash scripts/figure2.sh [EPOCHS] [extra dher train flags...]
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install.sh
epochs=${1:-20}; shift || true
out=results/figure2
mkdir -p "$out"
for corr in her decayed; do
  .venv/bin/dher train --env-id parking-v0 --algo td3 --correction "$corr" --epochs "$epochs" --n-cycles 10 \
    --n-workers 1 --diagnostic-pairs 50 --seed 0 --run-dir "runs/figure2-td3-$corr" --progress false "$@"
  cp "runs/figure2-td3-$corr/progress.csv" "$out/td3-$corr.csv"
done
.venv/bin/python -m dher.plots figure2 runs/figure2-td3-her runs/figure2-td3-decayed --out "$out/figure2.png"
