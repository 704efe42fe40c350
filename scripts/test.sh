#!/usr/bin/env bash
# Install (first time only) and run the default test suite (slow tests excluded), on two worker
# processes (pytest-xdist: one per core of a 2-core machine; each test keeps to its own temporary folder).
set -euo pipefail
main() {  # read whole before it runs: an edit while it runs cannot change what it does next
cd "$(dirname "$0")/.."
bash scripts/install.sh
exec .venv/bin/python -m pytest -q -n 2 "$@"
}
main "$@"; exit  # on one line: bash has read it before main runs
