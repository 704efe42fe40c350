#!/usr/bin/env bash
# Paper Figure 5: DH composed with the goal selectors (CHER, CHER_DH, MEP, MEP_DH), 3 seeds, on
# FetchPickAndPlace and FetchSlide: results/figure5/<env>/{curves.png,table.md}.
#   bash scripts/figure5.sh                                  # the paper's budget
#   SEEDS="0 1 2" EPOCHS=20 SET="n_workers=2" JOBS=1 bash scripts/figure5.sh
# Env vars as in scripts/table4.sh (ENVS, VARIANTS, SEEDS, EPOCHS, SET, JOBS, RAY, RUNS, OUT).
set -euo pipefail
main() {  # read whole before it runs: an edit while it runs cannot change what it does next
cd "$(dirname "$0")/.."
bash scripts/install.sh
for env in ${ENVS:-FetchPickAndPlace-v4 FetchSlide-v4}; do
  .venv/bin/dher compare --env-id "$env" --variants "${VARIANTS:-cher,cher_dh,mep,mep_dh}" \
    --seeds ${SEEDS:-0 1 2} --epochs "${EPOCHS:-50}" --jobs "${JOBS:-2}" ${RAY:+--ray "$RAY"} \
    --runs-root "${RUNS:-runs/figure5}" --out "${OUT:-results/figure5}/$env" --set ${SET:-}
done
}
main "$@"; exit  # on one line: bash has read it before main runs
