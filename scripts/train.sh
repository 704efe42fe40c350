#!/usr/bin/env bash
# Install (first time only) and train. With no arguments: the quick demo (HER on FetchReach-v4,
# 5 short epochs, a few minutes on 2 cores). Any arguments go to `dher train`, e.g.
#   bash scripts/train.sh --preset paper --env-id FetchPush-v4
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install.sh
if [ $# -eq 0 ]; then set -- --preset demo; fi
exec .venv/bin/dher train "$@"
