#!/usr/bin/env bash
# Decayed-HER against HER, several seeds, JOBS (default 2) runs at a time.
# Usage: bash scripts/dh_vs_her.sh ENV_ID EPOCHS "SEEDS" [extra dher train flags...]
#   bash scripts/dh_vs_her.sh FetchPush-v4 50 "0 1 2" --n-workers 1
# Writes results/dh_vs_her/<env><TAG>/{curves.png,table.md,<variant>-s<seed>.csv}; TAG (default
# empty) keeps runs with other flags apart, e.g. TAG=-sigma5 ... --dh-sigma 5.0
set -euo pipefail
main() {  # read whole before it runs: an edit while it runs cannot change what it does next
cd "$(dirname "$0")/.."
bash scripts/install.sh
env_id=$1 epochs=$2 seeds=$3
shift 3
name=${env_id//\//-}${TAG:-}
out=results/dh_vs_her/$name
mkdir -p "$out"
jobs=()
for seed in $seeds; do for corr in her decayed; do jobs+=("$corr $seed"); done; done
printf "%s\n" "${jobs[@]}" | xargs -P "${JOBS:-2}" -L 1 bash -c '
  corr=$0 seed=$1
  run=runs/dh_vs_her-'"$name"'-$corr-s$seed
  .venv/bin/dher train --env-id '"$env_id"' --correction $corr --seed $seed --epochs '"$epochs"' \
    --torch-threads 1 --run-dir $run --progress false '"$*"' > $run.log 2>&1 || { echo "failed: $run"; exit 1; }
  cp $run/progress.csv '"$out"'/$corr-s$seed.csv'
runs=(runs/dh_vs_her-"$name"-{her,decayed}-s*/)  # not the runs of a longer TAG
.venv/bin/python -m dher.plots curves --overwrite "${runs[@]}" --out "$out/curves.png"
.venv/bin/python -m dher.plots table --overwrite "${runs[@]}" --out "$out/table.md"
}
main "$@"; exit  # on one line: bash has read it before main runs
