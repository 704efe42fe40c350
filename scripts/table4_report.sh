#!/usr/bin/env bash
# The results page of a Table 4 study (scripts/study.sh) from its finished runs: the row of Table 4
# beside the paper's (each seed scored by its 100-episode evaluation), one row per seed (final
# evaluation, last 5 epochs, first epochs at 0.5 and 0.9, mean Q, value gap), differences from HER
# paired by seed with 95 % t intervals, Figure 4's curves (median, 25th-75th percentile), the value
# gap's curves, Decayed-HER's m, and the claims judged by the rule fixed before the runs (verdicts.md).
#   bash scripts/table4_report.sh results/table4/FetchPickAndPlace-v4 runs/table4-pickplace
# It reads the run folders under RUNS that OUT/MANIFEST.md marks done (restored from OUT/runs/ when
# their folders are gone); it trains nothing.
set -euo pipefail
main() {  # read whole before it runs: an edit while it runs cannot change what it does next
cd "$(dirname "$0")/.."
out=${1:?OUT} runs=${2:?RUNS}
# shellcheck source=scripts/restore_runs.sh
source scripts/restore_runs.sh
restore_runs "$out/runs" "$runs"
finished=()
while read -r name; do
  [ -f "$runs/$name/progress.csv" ] && finished+=("$runs/$name")
done < <({ grep -o '^| [^ ]* | [0-9]* | done' "$out/MANIFEST.md" || true; } | cut -d' ' -f2)
if [ ${#finished[@]} -eq 0 ]; then echo "no finished run yet: no results page"; exit 0; fi
plots() { .venv/bin/python -m dher.plots "$@" --overwrite > /dev/null; }  # --overwrite: pages written before reports carried dher's mark
plots table4 "${finished[@]}" --evals "$out/runs" --out "$out/table4.md"
plots seeds "${finished[@]}" --evals "$out/runs" --out "$out/seeds.md"
plots curves "${finished[@]}" --out "$out/curves.png"
for key in test_success diag_gap diag_gap_hindsight q_mean; do
  plots paired "${finished[@]}" --key "$key" --out "$out/paired_$key.md" || echo "no paired $key table (no HER run to pair with yet?)"
done
# ARCHER's critic learns rewards times its factors: its q_mean is on that scale, and a log written
# before dher logged diag_q_critic has its diag_gap on it too (docs/decisions.md, "Value-bias diagnostic")
note=$(python3 scripts/study_logs.py critic-note "$out")
if [ -n "$note" ]; then
  for f in seeds.md paired_diag_gap.md paired_q_mean.md; do [ -f "$out/$f" ] && printf '\n%s\n' "$note" >> "$out/$f"; done
fi
# the sample-efficiency claim: first epochs at 0.5 and 0.9, paired by seed
plots paired-first "${finished[@]}" --out "$out/paired_first_epoch.md" || echo "no paired first-epoch table (no HER run to pair with yet?)"
# the same over a 3-epoch moving mean (30 test episodes): one lucky epoch of 10 no longer counts
plots paired-first "${finished[@]}" --window 3 --out "$out/paired_first_epoch_w3.md" || true
# the claims, judged by the rule fixed before the runs (dher.plots.verdicts): PLANNED holds a line per
# --planned item (N, or LABEL=N: the pairs a variant's verdict needs), ALSO_BASELINE a line per label
# that every variant is judged against besides HER's (e.g. DDPG + DH: does ARCHER beat both?)
extra=()
while IFS= read -r item; do [ -n "$item" ] && extra+=(--planned "$item"); done <<< "${PLANNED:-}"
while IFS= read -r item; do [ -n "$item" ] && extra+=(--also-baseline "$item"); done <<< "${ALSO_BASELINE:-}"
plots verdicts "${finished[@]}" --evals "$out/runs" --window 3 "${extra[@]}" --out "$out/verdicts.md" \
  || echo "no verdicts (no HER run, or no run of an ALSO_BASELINE label, finished yet?)"
plots curves "${finished[@]}" --key diag_gap --out "$out/diag_gap.png" || true
# Decayed-HER's weight m over training: the share of sampled rows whose m is below 1e-3 (their
# literal-frame target is about 0, a reached goal's value) and the mean m; only DH runs log them
rm -f "$out/dh_m_below.png" "$out/dh_m_mean.png"  # none stale: only the finished runs' plots stand
if grep -q dh_m_mean "${finished[@]/%//progress.csv}"; then
  plots curves "${finished[@]}" --key dh_m_below_1e-3 --out "$out/dh_m_below.png"
  plots curves "${finished[@]}" --key dh_m_mean --out "$out/dh_m_mean.png"
fi
# the value-bias diagnostic at the same test success, not the same epoch (a failing policy is
# overestimated on its own goals whatever its correction): finished and unfinished runs' logs
python3 scripts/study_logs.py gap-by-success "$out" --out "$out/gap_by_success.md" > /dev/null
# the unfinished runs' logs against HER's of the same seed over the same epochs (logs, not results)
rm -f "$out/midrun.md"
if compgen -G "$out/runs/partial/*.csv" > /dev/null; then python3 scripts/study_logs.py midrun "$out" --out "$out/midrun.md" > /dev/null; fi
echo "wrote $out: table4.md seeds.md verdicts.md paired_*.md (paired_first_epoch.md and _w3.md too), midrun.md while a run is unfinished, gap_by_success.md, curves.png diag_gap.png and DH's m plots if a DH run finished (${#finished[@]} finished runs)"
}
main "$@"; exit  # on one line: bash has read it before main runs
