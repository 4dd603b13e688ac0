#!/usr/bin/env bash
# World-model training, 1 process vs 2 torchrun processes (gloo), the same global batch: the quick ANYmal-D
# fixed-32 model for 12 iterations (BENCHMARKS.md). Needs the quick dataset: mopo collect --config configs/anymal/collect.yaml
cd "$(dirname "$0")/.."
export OMP_NUM_THREADS=1 MPLBACKEND=Agg
PY=${PYTHON:-python}
common="--config configs/anymal/wm.yaml --config configs/wm/fixed32.yaml --config configs/anymal/wm_quick.yaml data.path=runs/collect/anymal_quick/dataset truncation.iterations=12 truncation.warmup_single_iterations=4 truncation.warmup_full_iterations=2 log.tensorboard=false torch_threads=1"
rm -rf runs/bench/ddp1 runs/bench/ddp2
mkdir -p runs/bench
s=$(date +%s.%N); $PY -m mopo.cli.main train-wm $common run_dir=runs/bench/ddp1 > runs/bench/ddp1.log 2>&1; e=$(date +%s.%N)
echo "1 process: $(echo "$e - $s" | bc) s"
s=$(date +%s.%N); $PY -m torch.distributed.run --nproc_per_node 2 -m mopo.cli.main train-wm $common run_dir=runs/bench/ddp2 > runs/bench/ddp2.log 2>&1; e=$(date +%s.%N)
echo "2 processes: $(echo "$e - $s" | bc) s"
$PY - <<'PY'
import json
for d in ("runs/bench/ddp1", "runs/bench/ddp2"):
    rows = [json.loads(l) for l in open(f"{d}/metrics.jsonl")]
    print(d, "train wall", round(rows[-1]["world_model/wall_time_s"], 1), "s; final val RMSE", round(rows[-1]["world_model/val_rmse_mean"], 4))
PY
