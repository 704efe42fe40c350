#!/usr/bin/env bash
# Install (first time only) and train. Unless --preset, --env-id or --resume is given, the
# quick demo runs (HER on FetchReach-v4, 5 short epochs, a few minutes on 2 cores).
# All arguments go to `dher train`, e.g.
#   bash scripts/train.sh --preset paper --env-id FetchPush-v4
set -euo pipefail
main() {  # read whole before it runs: an edit while it runs cannot change what it does next
cd "$(dirname "$0")/.."
bash scripts/install.sh
case " $* " in
  *" --preset"*|*" --env-id"*|*" --resume"*) ;;
  *) set -- --preset demo "$@" ;;
esac
exec .venv/bin/dher train "$@"
}
main "$@"; exit  # on one line: bash has read it before main runs
