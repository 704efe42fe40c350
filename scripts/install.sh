#!/usr/bin/env bash
# Create .venv (if missing) and install dher with its pinned dependencies.
# Usage: bash scripts/install.sh [--bench]   (--bench adds Stable-Baselines3 for the peer benchmark)
set -euo pipefail
main() {  # read whole before it runs: an edit while it runs cannot change what it does next
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
stamp=.venv/.dher-installed
want=$(cat requirements.txt pyproject.toml | sha1sum | cut -c1-12)
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  .venv/bin/python -m pip install -q --upgrade pip
  # torch first, alone, so that the CPU build is what satisfies every later requirement
  # (on a machine whose pip finds torch on PyPI alone, that is a CUDA build of several GB: set
  # TORCH_INDEX=https://download.pytorch.org/whl/cpu for the CPU one)
  .venv/bin/python -m pip install -q torch==2.13.0 ${TORCH_INDEX:+--index-url "$TORCH_INDEX"}
  .venv/bin/python -m pip install -q -r requirements.txt
  .venv/bin/python -m pip install -q --no-deps -e .
  echo "$want" > "$stamp"
fi
if [ "${1:-}" = "--bench" ]; then
  .venv/bin/python -m pip install -q -r requirements-bench.txt
fi
}
main "$@"; exit  # on one line: bash has read it before main runs
