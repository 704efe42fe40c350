#!/usr/bin/env bash
# Issue 13's study on FetchPush-v4: HER, BHER and the DH readings that did best on the stochastic
# testbed and the point env, 2 virtual workers x 30 epochs, 3 seeds, with the value-bias
# diagnostic (20 replayed pairs per epoch, returns rolled out until gamma^H < 1e-3).
#   bash scripts/push_study.sh            # run or resume what is left (about 19 core-hours in all)
#   STATUS=1 bash scripts/push_study.sh   # only write the manifest of what ran and what is left
#   ONLY_VARIANTS=her ONLY_SEEDS=1 bash scripts/push_study.sh   # only these runs now (the manifest stays whole)
#   TABLES=1 bash scripts/push_study.sh   # only the manifest and the tables, no run
# The study outlives sessions: a run's directory under $RUNS (checkpoints) is local, but each
# finished run's per-epoch log and config are committed under $OUT/runs/, and a run found there
# is restored (log and config, no checkpoint) and never run again.  A run cut off before its end
# resumes from its last checkpoint while $RUNS is still there, else starts afresh.
# The code runs from a snapshot of the commit the study started at ($RUNS/code, rebuilt from the
# commit MANIFEST.md names; a new study takes COMMIT, default HEAD; OUT/snapshot.patch, if there,
# is applied to it), so later edits in the work tree never change a run half-way.
# Runs go seed by seed (the pending variants of one seed at a time, JOBS in parallel).
# Env vars: VARIANTS SEEDS (the study's runs) ONLY_VARIANTS ONLY_SEEDS (the part to run now) EPOCHS
# JOBS RUNS OUT SET STATUS TABLES COMMIT.
set -euo pipefail
main() {  # read whole before it runs: an edit while it runs cannot change what it does next
cd "$(dirname "$0")/.."
bash scripts/install.sh > /dev/null
runs=${RUNS:-runs/study-push-w2}
out=${OUT:-results/study/FetchPush-v4-w2-30ep}
all_variants=${VARIANTS:-her,dh_literal,dh_scaled,bher}
all_seeds=${SEEDS:-0 1 2}
variants=${ONLY_VARIANTS:-$all_variants}
seeds=${ONLY_SEEDS:-$all_seeds}
code=$runs/code
mkdir -p "$runs" "$out/runs"
# shellcheck source=scripts/restore_runs.sh
source scripts/restore_runs.sh
snapshot_code "$code" "$out"
# restore the committed finished runs (their logs and configs) where the run directory is gone
restore_runs "$out/runs" "$runs"
grid() {  # the compare arguments for variants $1 and seeds $2 (its report: local, one folder a call; the
  # committed tables are written below, over every finished run)
  # shellcheck disable=SC2086
  echo compare --env-id FetchPush-v4 --variants "$1" --seeds $2 --epochs "${EPOCHS:-30}" --jobs "${JOBS:-2}" \
    --runs-root "$runs" --out "$runs/reports/${1//,/+}-s${2// /+}" --set n_workers=2 torch_threads=1 diagnostic_pairs=20 \
    diagnostic_horizon=-1 ${SET:-}
}
dher_() { PYTHONPATH=$code .venv/bin/dher "$@"; }
# runs that finished but whose logs are gone, named in $out/*/finished.txt: never rerun, and the
# manifest says where what is left of them is
lost=$(cat "$out"/*/finished.txt 2>/dev/null || true)
mark_lost() {
  local line name
  while IFS= read -r line; do
    name=$(echo "$line" | sed -n 's/^| \([^ ]*\) | .*/\1/p')
    if [ -n "$name" ] && echo "$lost" | grep -qx "$name" && ! echo "$line" | grep -q '| done'; then
      echo "$line" | sed 's/| [^|]* |$/| done, log lost (see README) |/'
    else
      echo "$line"
    fi
  done
}
# the command that runs (or resumes) this study, with the settings it was given
command="bash scripts/push_study.sh"
for v in VARIANTS SEEDS EPOCHS RUNS OUT SET; do
  [ -n "${!v:-}" ] && command="$v=\"${!v}\" $command"
done
finished_runs() {  # the runs MANIFEST.md marks done whose per-epoch logs are in $runs, one per line
  local name
  { grep -o '^| [^ ]* | [0-9]* | done' "$out/MANIFEST.md" || true; } | cut -d' ' -f2 | while read -r name; do
    if [ -f "$runs/$name/progress.csv" ]; then echo "$name"; fi
  done
}
manifest() {
  # shellcheck disable=SC2046
  { echo "# Manifest: $runs (code at commit $(cat "$code/COMMIT"))"; echo
    echo "Updated $(date -u +%Y-%m-%dT%H:%MZ). Command: \`$command\`."; echo
    if [ -f "$out/snapshot.patch" ]; then echo "The snapshot carries \`snapshot.patch\` (see README)."; echo; fi
    dher_ $(grid "$all_variants" "$all_seeds") --status | mark_lost; } > "$out/MANIFEST.md.tmp.$$"
  mv "$out/MANIFEST.md.tmp.$$" "$out/MANIFEST.md"  # written whole, then renamed: a kill leaves the old one
  # the finished runs' per-epoch logs and configs (small files; checkpoints stay under runs/), each replaced whole
  finished_runs | while read -r name; do
    cp "$runs/$name/progress.csv" "$out/runs/$name.csv.tmp.$$" && mv "$out/runs/$name.csv.tmp.$$" "$out/runs/$name.csv"
    if [ -f "$runs/$name/config.json" ]; then
      cp "$runs/$name/config.json" "$out/runs/$name.json.tmp.$$" && mv "$out/runs/$name.json.tmp.$$" "$out/runs/$name.json"
    fi
  done
}
manifest
if [ -n "${STATUS:-}" ]; then cat "$out/MANIFEST.md"; exit 0; fi
for seed in $seeds; do
  [ -n "${TABLES:-}" ] && break
  # shellcheck disable=SC2046
  pending=$(dher_ $(grid "$variants" "$seed") --status | mark_lost | awk -F' [|] ' '/^\| FetchPush/ && $3 !~ /^done/ {print $1}' \
            | sed 's/^| FetchPush-v4-//; s/-s[0-9]*$//' | paste -sd, -)
  if [ -n "$pending" ]; then
    # shellcheck disable=SC2046
    dher_ $(grid "$pending" "$seed") || true
    manifest
  fi
done
# the tables, by the work tree's plots (they read logs, they change no run): per key, one over the
# finished runs' folders (the tables leave a run still going, or cut off, out and say so: its last
# row is no final score), and one of each variant against HER seed by seed, with any run-summary files of
# runs whose logs are gone (seed0/summary.json here)
summaries=("$out"/*/summary.json)
[ -e "${summaries[0]}" ] || summaries=()
finished=()
while read -r name; do finished+=("$runs/$name"); done < <(finished_runs)
if [ ${#finished[@]} -eq 0 ]; then echo "no finished run: no tables"; exit 0; fi
paired_keys="test_success diag_gap diag_gap_hindsight diag_gap_original q_mean epoch_s"
own_keys="dh_m_mean dh_m_below_1e-3 dh_m_at_clip bher_w_mean bher_w_at_clip bher_w_below_1e-3"  # HER logs none
for key in $paired_keys $own_keys; do
  .venv/bin/python -m dher.plots table --overwrite "${finished[@]}" --key "$key" --out "$out/$key.md" > /dev/null || true
done
for key in $paired_keys; do
  .venv/bin/python -m dher.plots paired --overwrite "${summaries[@]}" "${finished[@]}" --key "$key" \
    --out "$out/paired_$key.md" > /dev/null || true
done
.venv/bin/python -m dher.plots curves --overwrite "${finished[@]}" --key diag_gap --out "$out/diag_gap.png" || true
.venv/bin/python -m dher.plots curves --overwrite "${finished[@]}" --key test_success --out "$out/test_success.png" || true
echo "wrote $out"
}
main "$@"; exit  # on one line: bash has read it before main runs
