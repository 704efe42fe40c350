#!/usr/bin/env bash
# Decayed-HER's readings against HER and BHER on one env, one `dher compare`:
#   bash scripts/readings.sh                      # the built-in point env, 5 seeds, 20 epochs x 10 cycles
#   ENV=dher/RiskyLine-v0 SET="diagnostic_pairs=50 diagnostic_horizon=-1" bash scripts/readings.sh
# Env vars: ENV VARIANTS SEEDS EPOCHS SET JOBS RUNS OUT (results/readings/<env>).
set -euo pipefail
main() {  # read whole before it runs: an edit while it runs cannot change what it does next
cd "$(dirname "$0")/.."
bash scripts/install.sh
env_id=${ENV:-dher/PointGoal-v0}
name=${env_id//\//-}
# shellcheck disable=SC2086
.venv/bin/dher compare --env-id "$env_id" \
  --variants "${VARIANTS:-her,bher,dh_shifted,dh_literal,dh_once,dh_scaled,dh_text}" --seeds ${SEEDS:-0 1 2 3 4} \
  --epochs "${EPOCHS:-20}" --jobs "${JOBS:-2}" --runs-root "${RUNS:-runs/readings-$name}" \
  --out "${OUT:-results/readings/$name}" --set n_workers=1 n_cycles=10 hidden=64 ${SET:-}
}
main "$@"; exit  # on one line: bash has read it before main runs
