#!/usr/bin/env bash
# Before the study's first run (issue 24): do 2 runs at once with 1 torch thread each finish more
# work per hour than 1 run with 2 threads?  Paper setting on FetchPickAndPlace-v4 (5 virtual
# workers, 40 updates of batch 256 per worker), fp32, env procs + lean step, the study's
# diagnostic, N_CYCLES cycles of 1 epoch; HER and DH; wall clock of each arrangement (start-up
# included) and the logged epoch_s (the epoch alone).
#   bash results/table4/FetchPickAndPlace-v4/jobs_check.sh > results/table4/FetchPickAndPlace-v4/jobs_check.txt
set -euo pipefail
cd "$(dirname "$0")/../../.."
tmp=${TMP_RUNS:-runs/jobs-check}
rm -rf "$tmp"; mkdir -p "$tmp"
cycles=${N_CYCLES:-10}
run() {  # $1 correction, $2 threads, $3 name
  .venv/bin/dher train --env-id FetchPickAndPlace-v4 --correction "$1" --torch-threads "$2" --epochs 1 \
    --n-cycles "$cycles" --precision fp32 --env-procs 2 --lean-env true --diagnostic-pairs 20 \
    --diagnostic-horizon -1 --tensorboard false --progress false --seed 0 --run-dir "$tmp/$3" > "$tmp/$3.log" 2>&1
}
echo "# $(lscpu | sed -n 's/^Model name: *//p'), $(nproc) cores, $(date -u +%Y-%m-%dT%H:%MZ), $cycles cycles of the paper setting"
for corr in her decayed; do
  t0=$(date +%s.%N); run "$corr" 2 "one-$corr"; t1=$(date +%s.%N)
  run "$corr" 1 "a-$corr" & run "$corr" 1 "b-$corr" & wait; t2=$(date +%s.%N)
  one=$(echo "$t1 - $t0" | bc); two=$(echo "$t2 - $t1" | bc)
  ep() { tail -1 "$tmp/$1/progress.csv" | cut -d, -f"$(head -1 "$tmp/$1/progress.csv" | tr ',' '\n' | grep -nx epoch_s | cut -d: -f1)"; }
  printf '%s: epoch_s (the epoch alone, no start-up): 1 run x 2 threads %.1f s; 2 runs x 1 thread %.1f and %.1f s; throughput ratio %.2f\n' \
    "$corr" "$(ep "one-$corr")" "$(ep "a-$corr")" "$(ep "b-$corr")" "$(echo "2 * $(ep "one-$corr") / ($(ep "a-$corr") + $(ep "b-$corr")) * 2 / 2" | bc -l)"
  printf '%s: 1 run x 2 threads %.1f s (%.2f runs/h-unit); 2 runs x 1 thread %.1f s for both (%.2f); ratio two/one in throughput %.2f\n' \
    "$corr" "$one" "$(echo "1 / $one * 1000" | bc -l)" "$two" "$(echo "2 / $two * 1000" | bc -l)" "$(echo "2 * $one / $two" | bc -l)"
done
rm -rf "$tmp"
