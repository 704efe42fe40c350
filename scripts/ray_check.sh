#!/usr/bin/env bash
# The Ray path end to end on this machine, in a side venv with the pinned dependencies and
# ray==2.61.0 (the project's .venv, which the studies use, is left alone): the slow Ray test, then
# `dher compare` and `dher offline-compare` through `--ray local` on the built-in point env at a tiny
# budget, the same commands again (nothing trained), with a larger budget (every run resumed), and
# the refusals of `--ray auto` without a cluster, of an address nothing answers at and of one that
# answers but is no Ray head (an HTTP server: Ray alone retries it without end), then a head of its own
# (`ray start --head`) joined by address.
#   bash scripts/ray_check.sh                    # VENV=/tmp/dher-ray-venv (made if missing), OUT=/tmp/dher-ray-check
#   VENV=/path/to/venv bash scripts/ray_check.sh # an existing venv with ray installed
# Prints what each step did; results/ray/check.txt is its output of 2026-12-24 (seventeenth session).
set -euo pipefail
main() {  # read whole before it runs: an edit while it runs cannot change what it does next
cd "$(dirname "$0")/.."
root=$PWD
venv=${VENV:-/tmp/dher-ray-venv} out=${OUT:-/tmp/dher-ray-check}
if [ ! -x "$venv/bin/python" ] || ! "$venv/bin/python" -c "import ray" 2>/dev/null; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install -q --upgrade pip
  "$venv/bin/pip" install -q torch==2.13.0 ${TORCH_INDEX:+--index-url "$TORCH_INDEX"}  # the CPU build first
  "$venv/bin/pip" install -q -r requirements.txt pytest 'ray==2.61.0'
fi
rm -rf "$out" && mkdir -p "$out"
py="$venv/bin/python"
export PYTHONPATH=$root PYTHONDONTWRITEBYTECODE=1 RAY_DISABLE_DOCKER_CPU_WARNING=1
echo "versions: $("$py" -c 'import ray, torch, numpy, gymnasium; print("ray", ray.__version__, "torch", torch.__version__, "numpy", numpy.__version__, "gymnasium", gymnasium.__version__)')"
echo "pip check: $("$venv/bin/pip" check 2>&1 | tail -1)"
cd "$out"
quiet() { grep -v -e WARNING -e 'INFO worker' -e '^$' || true; }
echo "== the slow Ray test"
"$py" -m pytest -q -p no:cacheprovider -m slow "$root/tests/test_experiments.py" -k ray_local 2>&1 | tail -1
tiny="n_workers=1 n_cycles=2 n_batches=2 batch_size=16 hidden=16 layers=1 n_test_rollouts=2 torch_threads=1"
compare() {
  "$py" -m dher compare --env-id dher/PointGoal-v0 --variants her,dh --seeds 0 1 --runs-root "$out/runs" \
    --out "$out/report" --set $tiny "$@" 2>&1 | quiet
}
rows() { for r in "$out"/runs/*/; do echo "  $(basename "$r"): $(($(wc -l < "$r/progress.csv") - 1)) epochs"; done; }
echo "== compare --ray local, 2 epochs"
compare --epochs 2 --ray local
rows
echo "== the same again (trains nothing)"
sums=$(md5sum "$out"/runs/*/progress.csv)
compare --epochs 2 --ray local
[ "$sums" = "$(md5sum "$out"/runs/*/progress.csv)" ] && echo "  logs unchanged" || echo "  LOGS CHANGED"
echo "== --epochs 3 (each run resumes from epoch 2)"
first=$(for f in "$out"/runs/*/progress.csv; do head -3 "$f"; done | md5sum)
compare --epochs 3 --ray local | tail -3
rows
[ "$first" = "$(for f in "$out"/runs/*/progress.csv; do head -3 "$f"; done | md5sum)" ] \
  && echo "  epochs 1-2 unchanged: resumed, not restarted" || echo "  EPOCHS 1-2 CHANGED"
echo "== --ray auto without a cluster, and an address nothing answers at (each exits 2)"
compare --epochs 4 --ray auto | tail -1 || true
compare --epochs 4 --ray 127.0.0.1:6399 | tail -1 || true
echo "== offline-compare --ray local on the point dataset"
"$py" -m dher generate --env point --out-dir "$out/data" 2>&1 | quiet | tail -1
"$py" -m dher offline-compare --datasets-dir "$out/data" --envs point --subsets mixed --methods gc,dh --seeds 0 1 \
  --ray local --runs-root "$out/offruns" --out "$out/offreport" \
  --set steps=20 bc_steps=5 warm_start=5 eval_every=10 eval_episodes=2 final_episodes=2 torch_threads=1 2>&1 \
  | quiet | grep -e finished -e '^| point'
for r in "$out"/offruns/*/; do echo "  $(basename "$r"): final step $("$py" -c "import json,sys; print(json.load(open(sys.argv[1]))['step'])" "$r/final.json")"; done
echo "== an address that answers but is no Ray head (an HTTP server), then a real head (ray start --head)"
"$py" -m http.server 8399 --bind 127.0.0.1 >/dev/null 2>&1 & web=$!
sleep 1
start=$(date +%s)
compare --epochs 4 --ray 127.0.0.1:8399 | tail -1 || true
echo "  refused after $(($(date +%s) - start)) s"
kill "$web"
"$venv/bin/ray" start --head --port 6398 --num-cpus 2 --include-dashboard false >/dev/null 2>&1
compare --epochs 4 --ray 127.0.0.1:6398 | tail -2
rows
"$venv/bin/ray" stop >/dev/null 2>&1
}
main "$@"; exit  # on one line: bash has read it before main runs
