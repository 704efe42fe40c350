#!/usr/bin/env bash
# The stochastic testbed (dher/RiskyLine-v0, where hindsight relabelling is biased and the optimal
# values are known exactly): variants x seeds with the value-bias diagnostic every epoch, then one
# table per diagnostic column and the curves of the gap to the exact optimal Q.
#   bash scripts/risky.sh                                   # HER, BHER, DH, DH literal; 5 seeds; 20 epochs
#   VARIANTS=her,dh_once SEEDS="0 1 2 3 4 5" bash scripts/risky.sh
# Env vars: VARIANTS SEEDS EPOCHS SET JOBS RUNS OUT (results/risky).
set -euo pipefail
main() {  # read whole before it runs: an edit while it runs cannot change what it does next
cd "$(dirname "$0")/.."
bash scripts/install.sh
out=${OUT:-results/risky}
# shellcheck disable=SC2086
.venv/bin/dher compare --env-id dher/RiskyLine-v0 --variants "${VARIANTS:-her,bher,dh_shifted,dh_literal}" \
  --seeds ${SEEDS:-0 1 2 3 4} --epochs "${EPOCHS:-20}" --jobs "${JOBS:-2}" --runs-root "${RUNS:-runs/risky}" \
  --out "$out/compare" --set n_workers=1 n_cycles=10 hidden=64 diagnostic_pairs=50 diagnostic_horizon=-1 ${SET:-}
for key in diag_gap diag_gap_exact diag_gap_exact_hindsight diag_jump_share diag_policy_q diag_policy_q_exact; do
  .venv/bin/python -m dher.plots table --overwrite "$out/compare" --key "$key" --out "$out/$key.md" > /dev/null
done
.venv/bin/python -m dher.plots curves --overwrite "$out/compare" --key diag_gap_exact --out "$out/gap_exact.png"
.venv/bin/python -m dher.plots curves --overwrite "$out/compare" --key diag_jump_share --out "$out/jump_share.png"
echo "wrote $out"
}
main "$@"; exit  # on one line: bash has read it before main runs
