#!/usr/bin/env bash
# Generate the 9 locomotion datasets of the paper's Table 5 (plus expert and random) by the
# D4RL recipe, at this machine's budget, then write their table.  NOT the D4RL files.
#   bash scripts/generate_datasets.sh                 # SAC from scratch: about 15 min per env on a core (walker2d 35)
#   REBUILD=1 bash scripts/generate_datasets.sh       # from the shipped policies and actions: minutes
# Env vars: ENVS (default "hopper halfcheetah walker2d"), SAC_STEPS (60000 for hopper and halfcheetah,
# 150000 for walker2d, whose 60k-step "expert" scored below its "medium"), DATASET_STEPS (50000),
# START_STEPS and EVAL_EVERY (SAC's random steps and evaluation interval: 5000, or a fifth / all of a
# smaller SAC_STEPS), OUT (datasets), SHIPPED (results/datasets: policies.pt, replay_actions.npz,
# generation.json, table5.md), OVERWRITE=1 (replace a generation or datasets already in OUT/<env>/:
# dher generate refuses them by default).  SHIPPED is written only by the documented budget (none of
# SAC_STEPS, DATASET_STEPS, START_STEPS, EVAL_EVERY set) or with SHIP=1; SHIP=0 never writes it.
set -euo pipefail
main() {  # read whole before it runs: an edit while it runs cannot change what it does next
cd "$(dirname "$0")/.."
bash scripts/install.sh
out=${OUT:-datasets} shipped=${SHIPPED:-results/datasets}
custom=${SAC_STEPS:-}${DATASET_STEPS:-}${START_STEPS:-}${EVAL_EVERY:-}
ship=${SHIP:-$([ -z "$custom" ] && echo 1 || echo 0)}  # a small trial never replaces the committed files
for env in ${ENVS:-hopper halfcheetah walker2d}; do
  if [ -n "${REBUILD:-}" ]; then
    OMP_NUM_THREADS=1 .venv/bin/dher generate --env "$env" --rebuild-from "$shipped/$env" \
      --dataset-steps "${DATASET_STEPS:-50000}" --out-dir "$out" ${OVERWRITE:+--overwrite}
  else
    default_steps=60000; [ "$env" = walker2d ] && default_steps=150000
    steps=${SAC_STEPS:-$default_steps}
    OMP_NUM_THREADS=1 .venv/bin/dher generate --env "$env" --total-steps "$steps" \
      --start-steps "${START_STEPS:-$(( steps < 5000 ? steps / 5 : 5000 ))}" \
      --eval-every "${EVAL_EVERY:-$(( steps < 5000 ? steps : 5000 ))}" --eval-episodes 3 \
      --dataset-steps "${DATASET_STEPS:-50000}" --out-dir "$out" ${OVERWRITE:+--overwrite}
    if [ "$ship" = 1 ]; then
      mkdir -p "$shipped/$env"
      cp "$out/$env/policies.pt" "$out/$env/replay_actions.npz" "$out/$env/generation.json" "$shipped/$env/"
    fi
  fi
done
# the table of every dataset in OUT; it replaces the committed one only if it lists every dataset that
# one does (generating one env into a fresh OUT must not drop the others' rows): else it goes to OUT
.venv/bin/python -m dher.offline.report datasets --overwrite "$out" --out "$out/table5.md"
names() { { grep -o '^| [A-Za-z0-9_-]* | [0-9]' "$1" || true; } | cut -d' ' -f2 | sort -u; }
if [ "$ship" != 1 ]; then
  echo "generate_datasets.sh: a budget of its own (or SHIP=0): the table is in $out/table5.md, $shipped is left as it is"
elif [ -f "$shipped/table5.md" ] && [ -n "$(comm -23 <(names "$shipped/table5.md") <(names "$out/table5.md"))" ]; then
  echo "generate_datasets.sh: $out lacks datasets $shipped/table5.md lists ($(comm -23 <(names "$shipped/table5.md") \
    <(names "$out/table5.md") | tr '\n' ' ')); the table of $out is in $out/table5.md, $shipped/table5.md is kept" >&2
else
  cp "$out/table5.md" "$shipped/table5.md"
fi
}
main "$@"; exit  # on one line: bash has read it before main runs
