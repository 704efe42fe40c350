# Sourced by the study scripts.
# snapshot_code CODE OUT: unless CODE/dher is there, write the code a study runs from into CODE: dher
# at the commit OUT/MANIFEST.md names (a new study: $COMMIT, default HEAD), with OUT/snapshot.patch
# applied if there (a change proven not to alter any number; the study's README says which).
snapshot_code() {
  local code=$1 out=$2 commit
  if [ -d "$code/dher" ]; then  # made already: it must carry the patch there is now, or none if none
    local want=none have
    [ -f "$out/snapshot.patch" ] && want=$(sha256sum < "$out/snapshot.patch" | cut -c1-16)
    have=$(cat "$code/PATCH" 2>/dev/null || echo none)
    if [ "$have" != "$want" ]; then
      echo "the code snapshot $code was made with patch $have, but $out/snapshot.patch is now $want: remove $code to rebuild it (only while no run of the study is half-way)" >&2
      return 1
    fi
    return 0
  fi
  commit=$(sed -n 's/^# Manifest: .*(code at commit \([0-9a-f]*\)).*/\1/p' "$out/MANIFEST.md" 2>/dev/null || true)
  commit=${commit:-${COMMIT:-$(git rev-parse HEAD)}}
  mkdir -p "$code"
  git archive "$commit" dher | tar -x -C "$code"
  echo "$commit" > "$code/COMMIT"
  if [ -f "$out/snapshot.patch" ]; then
    patch -s -p1 -d "$code" < "$out/snapshot.patch"
    sha256sum < "$out/snapshot.patch" | cut -c1-16 > "$code/PATCH"
  else
    echo none > "$code/PATCH"
  fi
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
      if [ -f "$dir/$name.run.json" ]; then cp "$dir/$name.run.json" "$runs/$name/run.json"; fi
    fi
  done
}
# keep_partial DIR RUNS NAME: commit-sized copy of an unfinished run's log, DIR/partial/NAME.csv, so
# the epochs a run has measured outlive its folder (folders and checkpoints may not survive into
# the next session).  The copy follows the run while the local log and the kept one are the same
# run (one a prefix of the other: a run grows, a resume rewrites its log from the checkpoint); a
# local log that is another run (its folder was lost and it restarted) first moves the kept one
# aside, to DIR/partial/NAME.lost-UTC.csv, which nothing overwrites.
keep_partial() {
  local dir=$1 runs=$2 name=$3 src dst n_src n_dst same=0
  src=$runs/$name/progress.csv; dst=$dir/partial/$name.csv
  [ -f "$src" ] || return 0
  mkdir -p "$dir/partial"
  if [ -f "$dst" ]; then
    n_src=$(wc -l < "$src"); n_dst=$(wc -l < "$dst")
    # compared without carriage returns: a log written with CRLF line ends (dher before 2026-12-21) and
    # the same rows with LF ones are one run
    if [ "$n_src" -ge "$n_dst" ]; then
      cmp -s <(head -n "$n_dst" "$src" | tr -d '\r') <(tr -d '\r' < "$dst") && same=1
    elif [ "$n_src" -ge 2 ]; then  # shorter, with an epoch: a resume that rewrote its log
      cmp -s <(head -n "$n_src" "$dst" | tr -d '\r') <(tr -d '\r' < "$src") && same=1
    fi
    if [ $same = 0 ]; then
      local lost k=1 stamp
      stamp=$(date -u +%Y%m%dT%H%M%SZ); lost=$dir/partial/$name.lost-$stamp.csv
      while [ -e "$lost" ]; do k=$((k + 1)); lost=$dir/partial/$name.lost-$stamp-$k.csv; done
      mv "$dst" "$lost"
    fi
  fi
  cp "$src" "$dst.tmp" && mv "$dst.tmp" "$dst"
}
