#!/usr/bin/env bash
# The GPU path in one short run, for a machine with CUDA (e.g. a lent device):
#   1. the training-step candidates on the GPU (bench_train.py --candidates --device cuda);
#   2. the whole demo on the GPU with a 10-minute budget, in a scratch folder.
# Prints both, and copies the demo's report to $OUT (when set) for reading afterwards.
# Usage: bash benchmarks/gpu_check.sh   (from the repository root; `make setup` first)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=.venv/bin/python
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader || true
$PY -c 'import torch, sys; sys.exit(0 if torch.cuda.is_available() else "no CUDA device visible to torch")'
$PY benchmarks/bench_train.py --candidates --device cuda --batch-size 128 --steps 20
root=$(mktemp -d)
.venv/bin/visclab demo --device cuda --budget-min 10 --root "$root"
if [ -n "${OUT:-}" ]; then
  cp -r "$root/runs/demo/report.md" "$root/runs/demo/plan.json" "$OUT/"
fi
