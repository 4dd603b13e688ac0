#!/usr/bin/env bash
# The GPU benchmark suite in one command (benchmarks/gpu_suite.py; BENCHMARKS.md says what it runs): imagination,
# world-model training and the MOPO-PPO iteration at the paper's sizes with TF32 off and on, and the paper-scale world
# model for a fixed number of iterations; one Markdown table on stdout, gpu_suite.md and gpu_suite.json in --out.
#   bash benchmarks/gpu_suite.sh [--dataset runs/collect/anymal_paper/dataset] [--out runs/bench/gpu_suite] [--device cuda:1]
set -euo pipefail
cd "$(dirname "$0")/.."
export MPLBACKEND=Agg PYTHONUNBUFFERED=1
exec "${PYTHON:-python}" benchmarks/gpu_suite.py "$@"
