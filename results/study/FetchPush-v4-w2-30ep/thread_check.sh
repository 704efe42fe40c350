#!/bin/bash
# Does the study's BHER run give the same numbers with 1 and 2 torch threads? BHER on FetchPush-v4
# with the study's settings and code snapshot, 2 epochs x 3 cycles, once per thread count, alone on
# the machine; then the per-epoch logs (all but the timings) and every checkpoint tensor compared.
# Usage: bash results/study/FetchPush-v4-w2-30ep/thread_check.sh [OUT_DIR]   (needs runs/study-push-w2/code)
set -euo pipefail
cd "$(git rev-parse --show-toplevel)"
export OUT=${1:-/tmp/thread_check}
for t in 1 2; do
  rm -rf "$OUT/t$t"
  /usr/bin/time -f "threads $t: %e s wall" env PYTHONPATH=runs/study-push-w2/code .venv/bin/dher train \
    --env-id FetchPush-v4 --correction bher --seed 7 --epochs 2 --n-cycles 3 --n-workers 2 \
    --diagnostic-pairs 20 --diagnostic-horizon -1 --torch-threads "$t" --run-dir "$OUT/t$t" --progress false
done
.venv/bin/python - <<'PY'
import csv, os, torch
out = os.environ["OUT"]
rows = [list(csv.DictReader(open(f"{out}/t{t}/progress.csv"))) for t in (1, 2)]
diff = [(i, k) for i, (a, b) in enumerate(zip(*rows)) for k in a
        if not k.endswith("_s") and a[k] != b.get(k)]  # all but the timings
print("log columns that differ (epoch, column):", diff[:20], "count", len(diff))
print("epoch_s t1:", [r["epoch_s"] for r in rows[0]], "t2:", [r["epoch_s"] for r in rows[1]])
a = torch.load(f"{out}/t1/checkpoint.pt", weights_only=False)
b = torch.load(f"{out}/t2/checkpoint.pt", weights_only=False)
def flat(d, p=""):
    if isinstance(d, dict):
        for k, v in d.items():
            yield from flat(v, p + "/" + str(k))
    elif torch.is_tensor(d):
        yield p, d
pairs = list(zip(flat(a), flat(b)))
same = sum(pa == pb and ta.shape == tb.shape and torch.equal(ta, tb) for (pa, ta), (pb, tb) in pairs)
print(f"checkpoint tensors bit-identical: {same} of {len(pairs)}")
PY
