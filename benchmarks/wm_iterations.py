"""The paper-scale world model trained for a fixed number of iterations, once per precision: seconds per iteration,
achieved GFLOP/s (the analytic FLOPs the trainer counts) and the final validation RMSE, from each run's
``metrics.jsonl``.

    python benchmarks/wm_iterations.py --dataset runs/collect/anymal_quick/dataset --device cuda --precisions fp32 tf32
    python benchmarks/wm_iterations.py --dataset runs/collect/anymal_paper/dataset --device cuda \
        --config configs/anymal/wm.yaml --config configs/wm/adaptive.yaml

By default the stack is ``configs/anymal/wm.yaml`` (2x256 GRU, 5 heads, per-head feedback, B = 1024 x 20 minibatches,
the dataset cached on the device) with fixed-32 truncation (``configs/wm/fixed32.yaml``: every main-phase rollout
takes all 32 steps, the costliest schedule, and no thresholds file is needed), trained for ``--warmup`` single-step
and full-horizon iterations and then ``--iterations`` main ones; ``key=value`` overrides follow the options. The
run of each precision is ``<out>/<precision>`` (a world model for ``ppo_iteration.py``).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import torch
from timing import add_precisions, set_precision

from worldmodel.base.config import load_config
from worldmodel.base.metrics import read_jsonl
from worldmodel.run.train_config import TrainConfig
from worldmodel.training.trainer import Trainer


def train(args: argparse.Namespace, precision: str, run_dir: Path) -> dict[str, float]:
    """Trains one run in ``precision``; its wall time, seconds per iteration, GFLOP/s and final validation RMSE."""
    set_precision(precision)
    single, full = args.warmup
    iterations = single + full + args.iterations
    overrides = [
        f"data.path={args.dataset}",
        f"run_dir={run_dir}",
        f"truncation.iterations={iterations}",
        f"truncation.warmup_single_iterations={single}",
        f"truncation.warmup_full_iterations={full}",
        f"device={args.device}",
        f"torch_threads={args.threads}",
        "log.tensorboard=false",
        *args.overrides,
    ]
    Trainer(load_config(TrainConfig, args.config, overrides)).fit()
    rows = read_jsonl(run_dir / "metrics.jsonl")
    wall = rows[-1]["world_model/wall_time_s"]
    validated = [row["world_model/val_rmse_mean"] for row in rows if row.get("world_model/val_rmse_mean") is not None]
    return {
        "iterations": iterations,
        "wall": wall,
        "per_iteration": wall / iterations,
        "gflops": rows[-1]["world_model/cumulative_flops"] / wall / 1e9,
        "val_rmse": validated[-1],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset", required=True, help="a dataset folder of the config's task (ANYmal-D)")
    parser.add_argument("--config", action="append", help="mopo train-wm configs, stacked (default: wm.yaml, fixed32)")
    parser.add_argument("--iterations", type=int, default=20, help="main-phase iterations")
    parser.add_argument("--warmup", type=int, nargs=2, default=[5, 2], help="single-step and full-horizon warm-up")
    parser.add_argument("--device", default="cuda")
    parser.add_argument("--threads", type=int, default=4, help="torch CPU threads")
    parser.add_argument("--out", help="folder of the runs, one per precision (default: a temporary folder)")
    add_precisions(parser)
    parser.add_argument("overrides", nargs="*", help="key=value overrides of the config, e.g. optim.batch_size=512")
    args = parser.parse_args()
    args.config = args.config or ["configs/anymal/wm.yaml", "configs/wm/fixed32.yaml"]
    with tempfile.TemporaryDirectory() as folder:
        out = Path(args.out or folder)
        results = {precision: train(args, precision, out / precision) for precision in args.precisions}
    name = torch.cuda.get_device_name(args.device) if args.device.startswith("cuda") else "cpu"
    print(f"device {args.device} ({name}), configs {' + '.join(args.config)}, overrides {args.overrides}")
    print("| precision | iterations | wall [s] | s/iteration | GFLOP/s | final val RMSE |")
    print("|---|---|---|---|---|---|")
    for precision, result in results.items():
        print(
            f"| {precision} | {result['iterations']} | {result['wall']:.1f} | {result['per_iteration']:.3f} "
            f"| {result['gflops']:,.1f} | {result['val_rmse']:.5f} |"
        )


if __name__ == "__main__":
    main()
