"""Side-by-side comparison of world-model training schedules (the shape of the paper's Table: results).

For each method config and seed: train (resuming finished runs), evaluate the 32-step and the 160-step
open-loop RMSE on validation data, and find the cumulative rollout steps, FLOPs and wall time at which
the run first reaches fixed-32's final validation RMSE (mean over the 32 steps, same seed). Prints a
Markdown table (mean ± std over seeds) and writes it with the raw numbers to ``--out``.

    python benchmarks/wm_compare.py --seeds 3 --out runs/bench/wm_compare \\
        configs/ant/wm_fixed32_quick.yaml configs/ant/wm_fixed8_quick.yaml \\
        configs/ant/wm_rwmu_quick.yaml configs/ant/wm_adaptive_quick.yaml

The first config is the reference (fixed-32).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from worldmodel.checkpoint import load_world_model
from worldmodel.config import load_config
from worldmodel.evaluate import EvalConfig, evaluate_run
from worldmodel.io import atomic_write_text
from worldmodel.metrics import read_jsonl
from worldmodel.trainer import TrainConfig, Trainer


def first_reaching(rows: list[dict], target: float) -> dict | None:
    """The first validated row whose mean validation RMSE is at or below ``target``."""
    for row in rows:
        value = row.get("world_model/val_rmse_mean")
        if value is not None and value <= target:
            return row
    return None


def run_method(config_path: str, seed: int, out: Path) -> dict:
    name = Path(config_path).stem
    run_dir = out / f"{name}_seed{seed}"
    config = load_config(TrainConfig, config_path, [f"seed={seed}", f"run_dir={run_dir}", "log.tensorboard=false"])
    trainer = Trainer(config)
    trainer.resume_if_possible()
    trainer.fit()
    loaded = load_world_model(run_dir, trainer.device)
    evaluation = evaluate_run(loaded, EvalConfig(runs=[str(run_dir)], max_windows=1024), trainer.device)
    rows = read_jsonl(run_dir / "metrics.jsonl")
    return {
        "method": name,
        "seed": seed,
        "rows": rows,
        "rmse_32": evaluation["short"]["rmse_mean"],
        "rmse_long": (evaluation.get("long") or {}).get("rmse_mean", float("nan")),
        "long_windows": (evaluation.get("long") or {}).get("windows", 0),
        "final_val": rows[-1]["world_model/val_rmse_mean"],
        "rollout_steps": rows[-1]["world_model/cumulative_rollout_steps"],
        "flops": rows[-1]["world_model/cumulative_flops"],
        "wall_s": rows[-1]["world_model/wall_time_s"],
    }


def mean_std(values: list[float], fmt: str = "{:.3f}") -> str:
    values = np.asarray(values, dtype=float)
    return f"{fmt.format(np.nanmean(values))} ± {fmt.format(np.nanstd(values))}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("configs", nargs="+", help="train-wm configs; the first one is the fixed-32 reference")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--out", type=Path, default=Path("runs/bench/wm_compare"))
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    results = {config: [run_method(config, seed, args.out) for seed in range(args.seeds)] for config in args.configs}
    reference = results[args.configs[0]]
    lines = [
        "| method | 32-step RMSE | 160-step RMSE | cum. rollout steps | Δ steps | steps to ref. RMSE | "
        "FLOPs to ref. RMSE [TFLOP] | wall to ref. RMSE [s] | total wall [s] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    ref_steps = np.mean([r["rollout_steps"] for r in reference])
    for runs in results.values():
        reach = [first_reaching(run["rows"], ref["final_val"]) for run, ref in zip(runs, reference, strict=True)]
        steps = [row["world_model/cumulative_rollout_steps"] if row else np.nan for row in reach]
        flops = [row["world_model/cumulative_flops"] / 1e12 if row else np.nan for row in reach]
        wall = [row["world_model/wall_time_s"] if row else np.nan for row in reach]
        total_steps = np.mean([r["rollout_steps"] for r in runs])
        reached = sum(row is not None for row in reach)
        lines.append(
            f"| {runs[0]['method']} | {mean_std([r['rmse_32'] for r in runs])} | "
            f"{mean_std([r['rmse_long'] for r in runs])} | {total_steps:,.0f} | "
            f"{100 * (total_steps / ref_steps - 1):+.0f}% | {mean_std(steps, '{:,.0f}')} ({reached}/{len(runs)}) | "
            f"{mean_std(flops, '{:.2f}')} | {mean_std(wall, '{:.0f}')} | "
            f"{mean_std([r['wall_s'] for r in runs], '{:.0f}')} |"
        )
    table = "\n".join(lines)
    print(table)
    raw = {config: [{k: v for k, v in run.items() if k != "rows"} for run in runs] for config, runs in results.items()}
    atomic_write_text(args.out / "table.md", table + "\n")
    atomic_write_text(args.out / "results.json", json.dumps(raw, indent=2) + "\n")


if __name__ == "__main__":
    main()
