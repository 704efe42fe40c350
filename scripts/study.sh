#!/usr/bin/env bash
# A study that outlives sessions: `dher compare` runs of one env, in parts (variants x seeds each),
# run or resumed from one code snapshot, JOBS runs at a time in the parts' order, with a committed manifest of what ran, on
# which CPU and in which precision, and what is left.  Sourced by a study's own script, which sets
#   ENV_ID  the env;  PARTS  one part per line, "variants|seeds" (e.g. "her,dh|0 1 2");
#   RUNS    the local run folders (checkpoints, never committed);  OUT  the committed results;
#   GRID_SET  the config overrides of every run;  EPOCHS  (50);  NAME  the study's script, for the
#   manifest's command line;  and may set EVAL_EPISODES (0: none) for a final evaluation of each
#   finished run, written beside its committed log as NAME.eval.json.
# Env vars a user sets: STATUS=1 (only the manifest), TABLES=1 (manifest and tables, no run),
# ONLY_VARIANTS / ONLY_SEEDS (only these runs now; the manifest stays whole), JOBS (2), COMMIT (the
# snapshot of a new study, default HEAD), PARTIAL_EVERY (600: seconds between copies of the unfinished
# runs' logs into $OUT/runs/partial/; 0: only when a run ends).
# A finished run's per-epoch log and config are committed under $OUT/runs/ and restored from there
# when its folder is gone, so it is never run again; a run cut off before its end resumes from its
# last checkpoint while its folder is there, else starts afresh (and machines.csv says so).
set -euo pipefail
# the whole script is one function, read before it runs: editing this file while a study runs
# (for hours) cannot change what the running one does next
main() {
cd "$(dirname "$0")/.."
bash scripts/install.sh > /dev/null
: "${ENV_ID:?}" "${PARTS:?}" "${RUNS:?}" "${OUT:?}" "${NAME:?}"
epochs=${EPOCHS:-50}
code=$RUNS/code
mkdir -p "$RUNS" "$OUT/runs"
# one study process at a time: a second would train the same run folders at once
# (STATUS and TABLES train nothing, so they run beside it)
if [ -z "${STATUS:-}${TABLES:-}" ]; then
  exec 9> "$RUNS/.study.lock"
  if ! flock -n 9; then echo "another $NAME is running on $RUNS (lock $RUNS/.study.lock); not starting a second" >&2; exit 1; fi
fi
# shellcheck source=scripts/restore_runs.sh
source scripts/restore_runs.sh
snapshot_code "$code" "$OUT"
restore_runs "$OUT/runs" "$RUNS"
dher_() { PYTHONPATH=$code .venv/bin/dher "$@"; }
grid() {  # the compare arguments for variants $1 and seeds $2 (its report: local, one folder a call)
  # shellcheck disable=SC2086
  echo compare --env-id "$ENV_ID" --variants "$1" --seeds $2 --epochs "$epochs" --jobs "${JOBS:-2}" \
    --runs-root "$RUNS" --out "$RUNS/reports/${1//,/+}-s${2// /+}" --set $GRID_SET
}
parts() { echo "$PARTS" | sed '/^ *$/d'; }
status_all() {  # the manifest's table rows, every part
  local part first=1
  while IFS='|' read -r v s; do
    # shellcheck disable=SC2046
    dher_ $(grid "$v" "$s") --status | if [ $first = 1 ]; then cat; else tail -n +3; fi
    first=0
  done < <(parts) | lost_folders
}
lost_folders() {  # a run "not started" whose folder is gone but whose log was kept: how far it had come
  # (a checkout without the run folders, or a session that lost them, said "not started" of a run at 24/50)
  local line name n
  while IFS= read -r line; do
    name=$(printf '%s\n' "$line" | sed -n 's/^| \([^ |]*\) | [0-9]* | not started |.*/\1/p')
    if [ -n "$name" ] && [ -f "$OUT/runs/partial/$name.csv" ]; then
      n=$(($(wc -l < "$OUT/runs/partial/$name.csv") - 1))
      line=${line/| not started |/| no folder here: its kept log (runs/partial/$name.csv) reached epoch $n of a run whose folder is gone; it restarts from scratch |}
    fi
    printf '%s\n' "$line"
  done
}
cpu() { lscpu | sed -n 's/^Model name: *//p' | head -1; }
native_bf16() { if grep -qE 'amx_bf16|avx512_bf16' /proc/cpuinfo; then echo yes; else echo no; fi; }
log_start() {  # one machines.csv row each time a run starts or resumes: when, where, from which epoch
  local name=$1 from=0
  [ -f "$RUNS/$name/progress.csv" ] && from=$(($(wc -l < "$RUNS/$name/progress.csv") - 1))
  [ -f "$OUT/machines.csv" ] || echo "utc,run,from_epoch,cpu,native_bf16,precision,torch_threads,jobs" > "$OUT/machines.csv"
  local prec threads
  prec=$(echo "$GRID_SET" | tr ' ' '\n' | sed -n 's/^precision=//p'); threads=$(echo "$GRID_SET" | tr ' ' '\n' | sed -n 's/^torch_threads=//p')
  echo "$(date -u +%Y-%m-%dT%H:%MZ),$name,$from,\"$(cpu)\",$(native_bf16),${prec:-fp32},${threads:-auto},${JOBS:-2}" >> "$OUT/machines.csv"
}
finished_runs() {  # the runs MANIFEST.md marks done whose per-epoch logs are in $RUNS
  local name
  { grep -o '^| [^ ]* | [0-9]* | done' "$OUT/MANIFEST.md" || true; } | cut -d' ' -f2 | while read -r name; do
    if [ -f "$RUNS/$name/progress.csv" ]; then echo "$name"; fi
  done
}
eval_stale() {  # whether evaluation $1 scored another epoch than log $2 ends at
  .venv/bin/python -c 'import csv, json, sys
ev = json.load(open(sys.argv[1])); rows = list(csv.DictReader(open(sys.argv[2])))
sys.exit(0 if rows and str(ev.get("epoch")) != rows[-1]["epoch"] else 1)' "$1" "$2"
}
copy_whole() { cp "$1" "$2.tmp.$$" && mv "$2.tmp.$$" "$2"; }  # a committed copy is replaced whole, never half-written
command="bash scripts/$NAME"
for v in EPOCHS JOBS; do [ -n "${!v:-}" ] && command="$v=\"${!v}\" $command"; done
manifest() {
  { echo "# Manifest: $RUNS (code at commit $(cat "$code/COMMIT"))"; echo
    echo "Updated $(date -u +%Y-%m-%dT%H:%MZ). Command: \`$command\`. Every run: \`--set $GRID_SET\`."; echo
    status_all
    if [ -f "$OUT/machines.csv" ]; then
      echo; echo "Where each run started or resumed (\`machines.csv\`: when, run, from epoch, CPU, native bf16, precision, torch threads, runs at once; until 2026-12-18T12:26Z a row was written when a call queued the run, so a run queued again at the same epoch had not started):"; echo
      echo "| utc | run | from epoch | CPU | native bf16 | precision | threads | jobs |"; echo "|---|---|---|---|---|---|---|---|"
      tail -n +2 "$OUT/machines.csv" | sed 's/"//g; s/,/ | /g; s/^/| /; s/$/ |/'
    fi; } > "$OUT/MANIFEST.md.tmp.$$"  # written whole, then renamed: a kill mid-way leaves the old manifest
  mv "$OUT/MANIFEST.md.tmp.$$" "$OUT/MANIFEST.md"
  finished_runs | while read -r name; do
    copy_whole "$RUNS/$name/progress.csv" "$OUT/runs/$name.csv"
    [ -f "$RUNS/$name/config.json" ] && copy_whole "$RUNS/$name/config.json" "$OUT/runs/$name.json"
    [ -f "$RUNS/$name/run.json" ] && copy_whole "$RUNS/$name/run.json" "$OUT/runs/$name.run.json"
    # evaluated once, and again if the kept evaluation scored another epoch than the log's last
    if [ "${EVAL_EPISODES:-0}" -gt 0 ] && [ -f "$RUNS/$name/checkpoint.pt" ] \
       && { [ ! -f "$OUT/runs/$name.eval.json" ] || eval_stale "$OUT/runs/$name.eval.json" "$RUNS/$name/progress.csv"; }; then
      dher_ evaluate "$RUNS/$name" --episodes "$EVAL_EPISODES" > "$OUT/runs/$name.eval.json.tmp" \
        && mv "$OUT/runs/$name.eval.json.tmp" "$OUT/runs/$name.eval.json"
    fi
  done
  keep_partials
}
keep_partials() {  # the unfinished runs' logs, kept under $OUT/runs/partial/ (restore_runs.sh,
  # keep_partial); a run that has finished has its whole log in $OUT/runs/, and its partial copy goes.
  # Called by manifest and every PARTIAL_EVERY seconds while runs train; one caller at a time.
  local done_now p name
  done_now=" $(finished_runs | tr '\n' ' ') "
  (
    flock 8
    for p in "$RUNS"/*/progress.csv; do
      [ -e "$p" ] || continue
      name=$(basename "$(dirname "$p")")
      if [[ $done_now == *" $name "* ]]; then rm -f "$OUT/runs/partial/$name.csv"
      else keep_partial "$OUT/runs" "$RUNS" "$name"; fi
    done
  ) 8> "$RUNS/.partial.lock"
  return 0
}
manifest
if [ -n "${STATUS:-}" ]; then cat "$OUT/MANIFEST.md"; exit 0; fi
pending_of() {  # the runs of variants $1 and seeds $2 not done, as "variant seed" lines, ONLY_* honoured
  local name variant seed
  # shellcheck disable=SC2046
  dher_ $(grid "$1" "$2") --status | awk -F' [|] ' '/^\| / && $2 ~ /^[0-9]+$/ && $3 !~ /^done/ {print $1, $2}' \
    | sed 's/^| //' | while read -r name seed; do
      variant=${name#"${ENV_ID//\//-}-"}; variant=${variant%-s*}
      if [ -n "${ONLY_VARIANTS:-}" ] && ! echo ",$ONLY_VARIANTS," | grep -q ",$variant,"; then continue; fi
      if [ -n "${ONLY_SEEDS:-}" ] && ! echo " $ONLY_SEEDS " | grep -q " $seed "; then continue; fi
      echo "$variant $seed"
    done
}
if [ -z "${TABLES:-}" ]; then
  # One queue of the pending runs, the parts in order and each part seed-major, JOBS at a time,
  # each run its own compare call: no core waits for the slowest run of a seed or a part, and a
  # done run (restored log, no checkpoint), which a grid call of an older code snapshot would train
  # afresh, is never in one. The manifest is refreshed whenever a run ends (its evaluation then
  # runs on the freed core), so the drain below leaves nothing to refresh.
  queue=()
  while IFS='|' read -r v s; do
    while read -r variant seed; do [ -n "$variant" ] && queue+=("$variant $seed"); done < <(pending_of "$v" "$s")
  done < <(parts)
  # between the runs' ends, their logs are kept every PARTIAL_EVERY seconds (600; 0: only at ends), so
  # a session cut off mid-run leaves its epochs in $OUT/runs/partial/; the ticker holds no study lock
  ticker=
  if [ "${PARTIAL_EVERY:-600}" -gt 0 ] && [ ${#queue[@]} -gt 0 ]; then
    # its output goes to a file: a sleep it leaves behind must not hold the study's stdout open
    ( while sleep "${PARTIAL_EVERY:-600}"; do keep_partials; done ) 9>&- > /dev/null 2>> "$RUNS/.partial.log" &
    ticker=$!
    trap 'stop_ticker' EXIT
  fi
  stop_ticker() { pkill -P "$ticker" 2> /dev/null || true; kill "$ticker" 2> /dev/null || true; }
  training() { jobs -rp | { if [ -n "$ticker" ]; then grep -vxF "$ticker"; else cat; fi; } | wc -l; }
  for item in ${queue[@]+"${queue[@]}"}; do
    while [ "$(training)" -ge "${JOBS:-2}" ]; do wait -n || true; manifest; done
    read -r variant seed <<< "$item"
    log_start "${ENV_ID//\//-}-$variant-s$seed"
    # shellcheck disable=SC2046
    dher_ $(JOBS=1 grid "$variant" "$seed") &
  done
  while [ "$(training)" -gt 0 ]; do wait -n || true; manifest; done
  if [ -n "$ticker" ]; then stop_ticker; fi
fi
}
main "$@"; exit  # on one line: bash has read it before main runs
