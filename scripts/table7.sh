#!/usr/bin/env bash
# Table 7 and Figure 6 on the generated datasets (NOT D4RL's files), at a budget set by env vars:
#   bash scripts/table7.sh                       # hopper, 3 seeds, 5000 steps: about 90 min on 2 cores
#   ENVS="hopper halfcheetah walker2d" STEPS=500000 BC_STEPS=300000 FINAL=100 bash scripts/table7.sh  # BRAC's budget
# Env vars: ENVS (hopper), SUBSETS (medium,medium-replay,medium-expert), METHODS (bcq,bear,brac,gc,dh), SEEDS (0 1 2),
# JOBS (2), DATASETS (datasets), RUNS (runs/table7), OUT (results/offline: the committed page; set it for a trial),
# STEPS (5000), BC_STEPS (2000), WARM (1000), EVERY (1000), EVAL (5), FINAL (20), VAE (256), and SET: more
# FIELD=VALUE overrides for every run (e.g. SET="pi_hidden=64 q_hidden=64").
# Needs the datasets: bash scripts/generate_datasets.sh (or REBUILD=1 for the shipped policies).
set -euo pipefail
main() {  # read whole before it runs: an edit while it runs cannot change what it does next
cd "$(dirname "$0")/.."
bash scripts/install.sh
.venv/bin/dher offline-compare --datasets-dir "${DATASETS:-datasets}" --envs ${ENVS:-hopper} \
  --subsets "${SUBSETS:-medium,medium-replay,medium-expert}" --methods "${METHODS:-bcq,bear,brac,gc,dh}" --seeds ${SEEDS:-0 1 2} --jobs "${JOBS:-2}" \
  --runs-root "${RUNS:-runs/table7}" --out "${OUT:-results/offline}" \
  --set steps="${STEPS:-5000}" bc_steps="${BC_STEPS:-2000}" warm_start="${WARM:-1000}" eval_every="${EVERY:-1000}" \
        eval_episodes="${EVAL:-5}" final_episodes="${FINAL:-20}" vae_hidden="${VAE:-256}" ${SET:-}
}
main "$@"; exit  # on one line: bash has read it before main runs
