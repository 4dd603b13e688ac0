"""The ``mopo`` command: one subcommand per pipeline stage, each a YAML config plus ``key=value`` overrides.

Examples::

    mopo collect --config configs/ant/collect.yaml
    mopo train-wm --config configs/ant/wm_adaptive_quick.yaml data.path=runs/collect/ant_quick/dataset
    mopo eval-wm runs=[runs/wm/ant_adaptive_quick,runs/wm/ant_fixed32_quick] out=runs/eval
    mopo calibrate --config configs/ant/calibrate_quick.yaml
    mopo train-policy --config configs/ant/mopo_quick.yaml lambda=1.0
    mopo evaluate policy=runs/mopo/ant_quick
    mopo sweep --config configs/ant/sweep_quick.yaml lambdas=[0,1,5] seeds=1
    mopo pipeline --config configs/ant/quick.yaml
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from tqdm import tqdm

from worldmodel.config import ConfigError, load_config


def _progress_bar(total: int, description: str, fields: Callable[[dict[str, Any]], dict[str, Any]]):
    """A tqdm bar fed by a library progress callback (library code never prints)."""
    bar = tqdm(total=total, desc=description, unit="it", dynamic_ncols=True)

    def update(info: dict[str, Any]) -> None:
        bar.n = int(info.get("iteration", bar.n))
        bar.set_postfix(fields(info), refresh=False)
        bar.refresh()

    return bar, update


def _run_collect(args: argparse.Namespace) -> int:
    from envs.collect import CollectConfig, CollectProgress, collect

    config = load_config(CollectConfig, args.config, args.overrides)
    total = config.iterations * config.num_envs * config.num_steps_per_env
    bar = tqdm(total=total, desc="collect", unit="tr", unit_scale=True, dynamic_ncols=True)

    def update(info: CollectProgress) -> None:
        bar.set_postfix(
            it=f"{info.iteration}/{info.iterations}",
            ret=f"{info.mean_return:.1f}",
            tps=f"{info.transitions_per_second:.0f}",
            refresh=False,
        )
        bar.update(info.transitions - bar.n)

    with bar:
        summary = collect(config, progress=update)
    from worldmodel.dataset import TrajectoryDataset

    summary["dataset_summary"] = TrajectoryDataset.open(summary["dataset"]).summary()
    print(json.dumps(summary, indent=2, default=str))
    return 0


def _run_train_wm(args: argparse.Namespace) -> int:
    from worldmodel.trainer import TrainConfig, Trainer

    config = load_config(TrainConfig, args.config, args.overrides)
    bar, update = _progress_bar(
        1,
        "train-wm",
        lambda info: {
            "phase": info.get("phase"),
            "h": f"{info.get('world_model/rollout_length', 0.0):.1f}",
            "val_rmse": f"{info.get('world_model/val_rmse_mean', float('nan')):.3f}",
        },
    )
    trainer = Trainer(config, progress=update)
    bar.total = trainer.schedule.total_iterations
    resumed = trainer.resume_if_possible()
    if resumed:
        bar.write(f"resuming {config.run_dir} at iteration {trainer.iteration}")
    with bar:
        metrics = trainer.fit()
    keys = ("world_model/val_rmse_mean", "world_model/cumulative_rollout_steps", "world_model/wall_time_s")
    print(json.dumps({key: metrics.get(key) for key in keys}, indent=2))
    return 0


def _run_eval_wm(args: argparse.Namespace) -> int:
    from worldmodel.evaluate import EvalConfig, evaluate_runs

    config = load_config(EvalConfig, args.config, args.overrides)
    report = evaluate_runs(config)
    table = {
        name: {
            "rmse_32": result["short"]["rmse_mean"],
            f"rmse_{config.long_horizon}": (result.get("long") or {}).get("rmse_mean"),
        }
        for name, result in report["results"].items()
    }
    print(json.dumps({"out": config.out, "rmse (mean over steps)": table}, indent=2))
    return 0


def _run_calibrate(args: argparse.Namespace) -> int:
    from worldmodel.calibrate import CalibrateConfig, calibrate

    config = load_config(CalibrateConfig, args.config, args.overrides)
    bar, update = _progress_bar(
        1, "calibrate", lambda info: {"phase": info.get("phase"), "seed_iteration": info.get("iteration")}
    )
    with bar:
        entry = calibrate(config, progress=update)
    print(json.dumps({"output": config.output, "thresholds": entry["thresholds"]}, indent=2))
    return 0


def _run_train_policy(args: argparse.Namespace) -> int:
    from mopo.train import load_mopo_config, train_policy

    config = load_mopo_config(args.config, args.overrides)
    bar, update = _progress_bar(
        config.iterations,
        "train-policy",
        lambda info: {
            "imagined": f"{info.get('imagination/episode_return', float('nan')):.1f}",
            "sim": f"{info.get('sim/return', float('nan')):.1f}",
        },
    )
    with bar:
        summary = train_policy(config, progress=update)
    print(json.dumps(summary, indent=2, default=str))
    return 0


def _run_evaluate(args: argparse.Namespace) -> int:
    from mopo.evaluate import evaluate_policy, load_evaluate_config

    report = evaluate_policy(load_evaluate_config(args.config, args.overrides))
    keys = ("imagined", "simulated", "gap")
    print(json.dumps({"out": report["out"], **{key: report[key] for key in keys}}, indent=2, default=str))
    return 0


def _run_sweep(args: argparse.Namespace) -> int:
    from mopo.sweep import load_sweep_config, run_sweep

    sweep, cell = load_sweep_config(args.config, args.overrides)
    total = len(sweep.lambdas) * sweep.seeds
    bar = tqdm(total=total, desc="sweep", unit="cell", dynamic_ncols=True)

    def update(info: dict[str, Any]) -> None:
        if "cell" in info:
            bar.n = info["cell"]
            bar.set_postfix({"lambda": info["lambda"], "seed": info["seed"]}, refresh=True)
        elif "iteration" in info:
            bar.set_postfix_str(f"it {info['iteration']}/{info['total']}", refresh=True)

    with bar:
        result = run_sweep(sweep, cell, progress=update)
        bar.n = total
    print(Path(result["report"]["table"]).read_text())
    print(json.dumps(result["report"], indent=2))
    return 0


def _run_pipeline(args: argparse.Namespace) -> int:
    from mopo.pipeline import PipelineConfig, run_pipeline

    config = load_config(PipelineConfig, args.config, args.overrides)
    bar = tqdm(desc="pipeline", dynamic_ncols=True, bar_format="{desc}: {postfix} [{elapsed}]")

    def update(stage: str, info: dict[str, Any]) -> None:
        shown = {key: info[key] for key in ("iteration", "iterations", "total", "cell", "lambda") if key in info}
        bar.set_description_str(f"pipeline [{stage}]")
        bar.set_postfix(shown, refresh=True)

    with bar:
        summary = run_pipeline(config, progress=update)
    print(Path(summary["report"]).read_text())
    print(json.dumps({"report": summary["report"], "timings": summary["timings"]}, indent=2))
    return 0


def _run_film(args: argparse.Namespace) -> int:
    from mopo.film import FilmConfig, make_film  # first: it selects the offscreen GL backend before mujoco loads

    summary = make_film(load_config(FilmConfig, args.config, args.overrides))
    keys = ("png", "video", "json", "start_row", "horizons", "joint_rmse")
    print(json.dumps({key: summary[key] for key in keys if key in summary}, indent=2))
    return 0


COMMANDS: dict[str, tuple[str, Callable[[argparse.Namespace], int]]] = {
    "collect": ("train PPO in the MuJoCo simulator and log every transition into a dataset", _run_collect),
    "train-wm": ("train an ensemble world model (fixed, adaptive, scripted or RWM-U schedule)", _run_train_wm),
    "eval-wm": ("per-step, 160-step and per-group RMSE of world models, with plots", _run_eval_wm),
    "calibrate": ("anchor@k thresholds from warm-up runs, written to a frozen-thresholds YAML", _run_calibrate),
    "train-policy": ("MOPO-PPO: rsl-rl PPO in the world model on r - lambda * u", _run_train_policy),
    "evaluate": ("a policy in MuJoCo and in imagination from the same held-out starts", _run_evaluate),
    "sweep": ("lambda x seed grid of train-policy + evaluate, resumable, with tables and plots", _run_sweep),
    "pipeline": ("collect -> world model -> lambda sweep -> evaluation -> report, resumable", _run_pipeline),
    "film": ("a world model's open-loop rollout rendered as ANYmal-D poses against the truth (PNG strip)", _run_film),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mopo", description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (help_text, _) in COMMANDS.items():
        command = sub.add_parser(name, help=help_text, description=help_text)
        command.add_argument("--config", type=Path, default=None, help="YAML config (see configs/)")
        command.add_argument("overrides", nargs="*", help="key=value overrides, e.g. optim.lr=3e-4")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``mopo`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return COMMANDS[args.command][1](args)
    except (ConfigError, ValueError, FileNotFoundError, FileExistsError) as error:
        print(f"mopo {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"mopo {args.command}: interrupted; rerun the same command to resume", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
