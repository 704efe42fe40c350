#!/usr/bin/env bash
# Paper Table 4 (final success of HER, ARCHER, Filtered-HER, BHER, Decayed-HER on the six tasks) and
# Figure 4 (their curves on FetchPush and HandManipulateEgg: results/table4/<env>/curves.png).
#   bash scripts/table4.sh                                   # the paper's budget: days on 2 cores
#   ENVS=FetchPush-v4 SEEDS="0 1 2" EPOCHS=30 SET="n_workers=2" JOBS=1 bash scripts/table4.sh
# Env vars: ENVS, VARIANTS (her,archer,filtered,bher,dh), SEEDS (0..5), EPOCHS (50), SET (config
# overrides for every run), JOBS (2), RAY (a Ray address: run on a cluster), RUNS, OUT.
# Running it again resumes unfinished runs; finished ones are kept.
set -euo pipefail
main() {  # read whole before it runs: an edit while it runs cannot change what it does next
cd "$(dirname "$0")/.."
bash scripts/install.sh
out=${OUT:-results/table4}
envs=${ENVS:-FetchPush-v4 FetchSlide-v4 FetchPickAndPlace-v4 HandManipulateBlockRotateXYZ-v1 HandManipulateEggRotate-v1 HandManipulatePenRotate-v1}
for env in $envs; do  # a study's committed folder (its MANIFEST.md) is never a grid's output: refused before any run
  if [ -f "$out/$env/MANIFEST.md" ]; then
    echo "table4.sh: $out/$env holds a study's results ($(sed -n 's/.*Command: `\([^`]*\)`.*/\1/p' "$out/$env/MANIFEST.md" | head -1)); its curves and tables would be replaced: set OUT to another folder" >&2
    exit 2
  fi
done
for env in $envs; do
  .venv/bin/dher compare --env-id "$env" --variants "${VARIANTS:-her,archer,filtered,bher,dh}" \
    --seeds ${SEEDS:-0 1 2 3 4 5} --epochs "${EPOCHS:-50}" --jobs "${JOBS:-2}" ${RAY:+--ray "$RAY"} \
    --runs-root "${RUNS:-runs/table4}" --out "$out/$env" --set ${SET:-}
done
dirs=()
for env in $envs; do dirs+=("$out/$env"); done
.venv/bin/python -m dher.plots table4 --overwrite "${dirs[@]}" --out "$out/table4.md"
}
main "$@"; exit  # on one line: bash has read it before main runs
