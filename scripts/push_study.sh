#!/usr/bin/env bash
# Issue 13's study on FetchPush-v4: HER, BHER and the DH readings that did best on the stochastic
# testbed and the point env, 2 virtual workers x 30 epochs, 3 seeds, with the value-bias
# diagnostic (20 replayed pairs per epoch, returns rolled out until gamma^H < 1e-3).
#   bash scripts/push_study.sh            # run or resume; about 19 core-hours in all (BHER ~3 h a run)
#   STATUS=1 bash scripts/push_study.sh   # only write the manifest of what ran and what is left
# Runs go seed-major (every variant's seed 0 first), so an interrupted study is usable early;
# run the same command again to resume (finished runs are kept, others go on from their last
# checkpoint). The code runs from a snapshot of the commit the study started at ($RUNS/code),
# so later edits in the work tree never change a run half-way; the manifest names that commit.
# Env vars: VARIANTS SEEDS EPOCHS JOBS RUNS OUT SET STATUS.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install.sh > /dev/null
runs=${RUNS:-runs/study-push-w2}
out=${OUT:-results/study/FetchPush-v4-w2-30ep}
code=$runs/code
mkdir -p "$runs" "$out"
if [ ! -d "$code/dher" ]; then
  mkdir -p "$code"
  git archive HEAD dher | tar -x -C "$code"
  git rev-parse HEAD > "$code/COMMIT"
fi
args=(compare --env-id FetchPush-v4 --variants "${VARIANTS:-her,dh_literal,dh_scaled,bher}"
      --seeds ${SEEDS:-0 1 2} --epochs "${EPOCHS:-30}" --jobs "${JOBS:-2}" --runs-root "$runs" --out "$out/compare"
      # shellcheck disable=SC2086
      --set n_workers=2 torch_threads=1 diagnostic_pairs=20 diagnostic_horizon=-1 ${SET:-})
# the command that runs (or resumes) this study, with the settings it was given
command="bash scripts/push_study.sh"
for v in VARIANTS SEEDS EPOCHS JOBS RUNS OUT SET; do
  [ -n "${!v:-}" ] && command="$v=\"${!v}\" $command"
done
manifest() {
  { echo "# Manifest: $runs (code at commit $(cat "$code/COMMIT"))"; echo
    echo "Updated $(date -u +%Y-%m-%dT%H:%MZ). Command: \`$command\`."; echo
    PYTHONPATH=$code .venv/bin/dher "${args[@]}" --status; } > "$out/MANIFEST.md"
  # the finished runs' per-epoch logs (small CSVs; checkpoints stay under runs/)
  mkdir -p "$out/runs"
  { grep -o '^| [^ ]* | [0-9]* | done' "$out/MANIFEST.md" || true; } | cut -d' ' -f2 | while read -r name; do
    cp "$runs/$name/progress.csv" "$out/runs/$name.csv"
  done
}
manifest
if [ -n "${STATUS:-}" ]; then cat "$out/MANIFEST.md"; exit 0; fi
PYTHONPATH=$code .venv/bin/dher "${args[@]}" || true
manifest
for key in diag_gap diag_gap_hindsight diag_gap_original q_mean dh_m_mean dh_m_below_1e-3 dh_m_at_clip epoch_s; do
  PYTHONPATH=$code .venv/bin/python -m dher.plots table "$out/compare" --key "$key" --out "$out/$key.md" > /dev/null || true
done
PYTHONPATH=$code .venv/bin/python -m dher.plots curves "$out/compare" --key diag_gap --out "$out/diag_gap.png" || true
echo "wrote $out"
