#!/usr/bin/env bash
# Issue 24's study: the FetchPickAndPlace-v4 row of Table 4 at the paper's setting (Table 3: 50
# epochs x 50 cycles, 5 virtual workers x 2 rollouts, 40 updates of batch 256 per worker, |R| = 1e6),
# fp32, env procs + lean step (both bit-identical to the plain path), the value-bias diagnostic on
# (20 replayed pairs per epoch, returns rolled out until gamma^H < 1e-3; its own generator, so it
# changes nothing a run learns), each finished run evaluated on 100 episodes.  In the issue's order:
#   1. HER and Decayed-HER (dher's default reading), seeds 0-2;
#   2. ARCHER with two factors on seed 0 (archer: 2 / 1, archer_3: 3 / 1), Filtered-HER seeds 0-2,
#      then the better ARCHER on seeds 1 and 2: picked by scripts/pick_best.py from seed 0's two
#      100-episode evaluations once both exist (recorded in OUT/archer_best.md), or given as ARCHER_BEST;
#   3. HER and Decayed-HER, seeds 3 and 4.
#   bash scripts/pickplace_study.sh             # run or resume what is left (days on 2 cores)
#   STATUS=1 bash scripts/pickplace_study.sh    # only the manifest
#   TABLES=1 bash scripts/pickplace_study.sh    # manifest and results page, no run
#   ONLY_VARIANTS=dh ONLY_SEEDS=0 bash scripts/pickplace_study.sh
# 2 runs at once with 1 torch thread each: measured against 1 run with 2 threads before the first
# run (results/table4/FetchPickAndPlace-v4/jobs_check.sh, jobs_check.txt).
set -euo pipefail
main() {  # read whole before it runs (see study.sh)
export ENV_ID=FetchPickAndPlace-v4 NAME=pickplace_study.sh EVAL_EPISODES=100
export RUNS=${RUNS:-runs/table4-pickplace} OUT=${OUT:-results/table4/FetchPickAndPlace-v4}
export GRID_SET="precision=fp32 env_procs=2 lean_env=true torch_threads=${THREADS:-1} diagnostic_pairs=20 diagnostic_horizon=-1"
cd "$(dirname "$0")/.."  # RUNS and OUT are relative to the checkout, as in study.sh
here=scripts
best=${ARCHER_BEST:-}  # unset: picked from seed 0's two evaluations once both exist, and recorded
[ -n "$best" ] || best=$(python3 "$here/pick_best.py" "$OUT/runs" "$ENV_ID-archer-s0" "$ENV_ID-archer_3-s0" \
  --record "$OUT/archer_best.md")
case "$best" in ""|archer|archer_3) ;; *) echo "ARCHER_BEST is archer or archer_3, not '$best'" >&2; exit 2 ;; esac
PARTS="her,dh|0 1 2
archer,archer_3|0
filtered|0 1 2
${best:+$best|1 2}
her,dh|3 4"
export PARTS
bash "$here/study.sh"
[ -n "${STATUS:-}" ] && exit 0
# the issue's claims: DH above HER (5 pairs), ARCHER above both HER and DH (3 pairs), Filtered-HER (3)
PLANNED=$'3\nDDPG + DH=5' ALSO_BASELINE="DDPG + DH" bash "$here/table4_report.sh" "$OUT" "$RUNS"
}
main "$@"; exit  # on one line: bash has read it before main runs
