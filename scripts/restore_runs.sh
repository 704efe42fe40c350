# Sourced by the study scripts.
# snapshot_code CODE OUT: unless CODE/dher is there, write the code a study runs from into CODE: dher
# at the commit OUT/MANIFEST.md names (a new study: $COMMIT, default HEAD), with OUT/snapshot.patch
# applied if there (a change proven not to alter any number; the study's README says which).
snapshot_code() {
  local code=$1 out=$2 commit
  [ -d "$code/dher" ] && return 0
  commit=$(sed -n 's/^# Manifest: .*(code at commit \([0-9a-f]*\)).*/\1/p' "$out/MANIFEST.md" 2>/dev/null || true)
  commit=${commit:-${COMMIT:-$(git rev-parse HEAD)}}
  mkdir -p "$code"
  git archive "$commit" dher | tar -x -C "$code"
  echo "$commit" > "$code/COMMIT"
  if [ -f "$out/snapshot.patch" ]; then patch -s -p1 -d "$code" < "$out/snapshot.patch"; fi
}
# restore_runs DIR RUNS [GLOB]: for each committed run log
# DIR/NAME.csv (matching GLOB, default *.csv) whose run folder RUNS/NAME has no progress.csv,
# make that folder from the log and its config DIR/NAME.json (run folders and checkpoints do not
# outlive a session; the committed logs and configs do).
restore_runs() {
  local dir=$1 runs=$2 glob=${3:-*.csv} csv name
  for csv in "$dir"/$glob; do
    [ -e "$csv" ] || continue
    name=$(basename "$csv" .csv)
    if [ ! -f "$runs/$name/progress.csv" ]; then
      mkdir -p "$runs/$name"
      cp "$csv" "$runs/$name/progress.csv"
      if [ -f "$dir/$name.json" ]; then cp "$dir/$name.json" "$runs/$name/config.json"; fi
    fi
  done
}
