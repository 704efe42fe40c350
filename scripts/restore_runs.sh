# Sourced by the study scripts.  restore_runs DIR RUNS [GLOB]: for each committed run log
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
