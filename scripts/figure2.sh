#!/usr/bin/env bash
# Paper Figure 2 at a budget this machine runs: TD3 and TD3 + DH on parking-v0, the critic's
# value of PAIRS replayed (s, a, g) pairs against their Monte-Carlo return under the current
# policy, every epoch.  HORIZON -1 (default) rolls each return out until gamma^H < 1e-3, the
# infinite-horizon value the critic learns (about 690 steps at gamma 0.99); 0 stops at the
# episode length T, which misses a gamma^T tail.  Seed 0's runs are named td3-<correction>,
# other seeds' td3-<correction>-s<seed>; the figure averages the seeds of each correction and
# figure2.md lists the final values and gaps.
# Usage: [PAIRS=20] [HORIZON=-1] [SEEDS=0] [CORRECTIONS="her decayed"] [TAG=] [RUNS=runs/figure2-h-1]
#        [OUT=results/figure2] [PLOT=1] bash scripts/figure2.sh [EPOCHS] [extra dher train flags...]
# TAG names runs given extra flags (runs td3-<correction><TAG>[-s<seed>]), e.g. the literal frame:
#   CORRECTIONS=decayed TAG=-literal SEEDS="0 1 2" bash scripts/figure2.sh 10 --dh-frame literal
# Each finished run's log and config are committed in OUT (td3-*.csv, td3-*.json); a run found
# there with EPOCHS epochs is restored into RUNS (run folders do not outlive a session) and not
# run again, and the figure shows every run of OUT.  A run found with other settings than the
# command's (scripts/same_settings.py: another frame, other pairs) is refused, not counted; one
# with fewer epochs goes on from its checkpoint, where its folder has one.
set -euo pipefail
main() {  # read whole before it runs: an edit while it runs cannot change what it does next
cd "$(dirname "$0")/.."
bash scripts/install.sh
epochs=${1:-20}; shift || true
pairs=${PAIRS:-20}
horizon=${HORIZON:--1}
runs=${RUNS:-runs/figure2-h$horizon}
out=${OUT:-results/figure2}
mkdir -p "$out" "$runs"
rows() { [ -f "$1" ] && echo $(( $(wc -l < "$1") - 1 )) || echo 0; }
shopt -s nullglob
# the committed runs, restored where their folder is gone
# shellcheck source=scripts/restore_runs.sh
source scripts/restore_runs.sh
restore_runs "$out" "$runs" "td3-*.csv"
for seed in ${SEEDS:-0}; do
  suffix=$([ "$seed" = 0 ] && echo "" || echo "-s$seed")
  for corr in ${CORRECTIONS:-her decayed}; do
    name="td3-$corr${TAG:-}$suffix"
    run="$runs/$name"
    flags=(--env-id parking-v0 --algo td3 --correction "$corr" --epochs "$epochs" --n-cycles 10 --n-workers 1
           --diagnostic-pairs "$pairs" --diagnostic-horizon "$horizon" --seed "$seed" --run-dir "$run" --progress false "$@")
    # a run made before (committed, or a folder of RUNS) counts only if this command would make it the same way
    for made in "$out/$name.json" "$run/config.json"; do
      [ -f "$made" ] || continue
      if ! other=$(.venv/bin/python scripts/same_settings.py "$made" -- "${flags[@]}"); then
        echo "$name: $made was made with other settings than this command's: $other; give the flags it was made" \
             "with, or another TAG (or OUT and RUNS)" >&2
        exit 2
      fi
    done
    if [ "$(rows "$out/$name.csv")" -ge "$epochs" ] && [ -f "$out/$name.json" ]; then
      echo "$name: done (committed in $out)"; continue
    fi
    if [ -f "$run/checkpoint.pt" ]; then  # a longer budget, or a run cut off: it goes on from its checkpoint
      .venv/bin/dher train --resume "$run" --epochs "$epochs" --progress false
    elif [ -f "$run/progress.csv" ]; then
      echo "$name: $run logs $(rows "$run/progress.csv") epochs and has no checkpoint to go on from (restored from" \
           "$out, whose runs keep no checkpoint): remove $run and $out/$name.csv, .json to run it afresh" >&2
      exit 2
    else
      .venv/bin/dher train "${flags[@]}"
    fi
    cp "$run/progress.csv" "$out/$name.csv"
    cp "$run/config.json" "$out/$name.json"
  done
done
if [ "${PLOT:-1}" = 1 ]; then
  # every run of this folder, so that runs made by separate calls end up in one figure
  dirs=()
  for csv in "$out"/td3-*.csv; do
    run="$runs/$(basename "$csv" .csv)"
    [ -f "$run/config.json" ] && dirs+=("$run")
  done
  .venv/bin/python -m dher.plots figure2 --overwrite "${dirs[@]}" --out "$out/figure2.png"
  .venv/bin/python -m dher.plots figure2-table --overwrite "${dirs[@]}" --out "$out/figure2.md"
fi
}
main "$@"; exit  # on one line: bash has read it before main runs
