"""The ``mopo`` command: one subcommand per pipeline stage, each YAML configs plus ``key=value`` overrides.

``--config`` may be given several times: the files stack in order, a later one overriding an earlier one (a robot's
world model, a truncation variant, a size tier), and the ``key=value`` overrides come last (configs/README.md).

Examples::

    mopo collect --config configs/ant/collect.yaml
    mopo train-wm --config configs/ant/wm.yaml --config configs/wm/adaptive.yaml --config configs/ant/wm_quick.yaml
    mopo eval-wm runs=[runs/wm/ant_adaptive_quick,runs/wm/ant_fixed32_quick] out=runs/eval
    mopo calibrate --config configs/ant/calibrate_quick.yaml
    mopo compare --config configs/ant/compare_quick.yaml seeds=1
    mopo train-policy --config configs/ant/mopo_quick.yaml lambda=1.0
    mopo evaluate policy=runs/mopo/ant_quick
    mopo sweep --config configs/ant/sweep_quick.yaml lambdas=[0,1,5] seeds=1
    mopo pipeline --config configs/ant/quick.yaml
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from tqdm import tqdm

from mopo.cells import CellsFailedError
from worldmodel.config import ConfigError, load_config
from worldmodel.errors import NonFiniteTrainingError

PROGRESS_SECONDS = "MOPO_PROGRESS_SECONDS"
"""Environment variable: seconds between plain progress lines when stderr is not a terminal (default 10)."""

# Progress fields shown after the iteration, in this order: (key, format); a missing or non-finite value is left out.
_FIELDS = (
    ("status", "{}"),
    ("mean_return", "return {:.1f}"),
    ("transitions_per_second", "{:,.0f} tr/s"),
    ("world_model/rollout_length", "rollout length {:.1f}"),
    ("world_model/val_rmse_mean", "val RMSE {:.3f}"),
    ("imagination/episode_return", "imagined return {:.1f}"),
    ("sim/return", "sim return {:.1f}"),
)


def _elapsed(seconds: float) -> str:
    minutes, secs = divmod(int(seconds), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours}:{minutes:02d}:{secs:02d}" if hours else f"{minutes:02d}:{secs:02d}"


def _scope(info: dict[str, Any]) -> str | None:
    """``cell 2/6 (wm_fixed32_quick, seed 1)`` from a cell update of ``mopo sweep`` or ``mopo compare``."""
    if "cell" not in info:
        return None
    tags = [str(info["variant"])] if "variant" in info else []
    tags += [f"λ {info['lambda']:g}"] if "lambda" in info else []
    tags += [f"seed {info['seed']}"] if "seed" in info else []
    return f"cell {info['cell'] + 1}/{info['cells']}" + (f" ({', '.join(tags)})" if tags else "")


class Progress:
    """The progress display of every command, fed by library progress callbacks (library code never prints).

    In a terminal it is a tqdm bar. Without one (a pipe, a log file, CI) it writes plain lines to stderr: one when
    the stage, the cell or the training phase changes, otherwise at most one every ``MOPO_PROGRESS_SECONDS``
    (10 s), e.g. ``pipeline collect: iteration 10/66, return 3.2, 1,700 tr/s, 00:12 elapsed``.

    Args:
        command: The command's name, the start of every line.
    """

    def __init__(self, command: str) -> None:
        self.command = command
        self.start = time.monotonic()
        try:
            self.interval = float(os.environ.get(PROGRESS_SECONDS, "10"))
        except ValueError as error:
            raise ConfigError(f"{PROGRESS_SECONDS} must be a number of seconds, e.g. 10 or 0 (every update)") from error
        self.bar = tqdm(desc=command, unit="it", dynamic_ncols=True) if sys.stderr.isatty() else None
        self.stage: str | None = None
        self.scope: str | None = None
        self.label: str | None = None
        self.last_line = -float("inf")
        self.pending: str | None = None

    def update(self, info: Any, stage: str | None = None) -> None:
        """Shows one update: a progress dict or dataclass instance (``iteration``, ``total``/``iterations``,
        ``phase``, the cell keys of a sweep or comparison, and the metrics in ``_FIELDS``); ``stage`` names a
        pipeline stage."""
        info = info if isinstance(info, dict) else dataclasses.asdict(info)
        if stage != self.stage:
            self.stage, self.scope = stage, None
        self.scope = _scope(info) or self.scope
        label = " ".join(part for part in (self.command, stage, self.scope, info.get("phase")) if part)
        done, total = info.get("iteration"), info.get("total", info.get("iterations"))
        parts = [f"iteration {done}/{total}"] if done is not None and total is not None else []
        for key, fmt in _FIELDS:
            value = info.get(key)
            if isinstance(value, str) or (isinstance(value, int | float) and math.isfinite(value)):
                parts.append(fmt.format(value))
        if self.bar is not None:
            self.bar.set_description_str(label, refresh=False)
            if total is not None:
                self.bar.total = total
            if done is not None:
                self.bar.n = done
            self.bar.set_postfix_str(", ".join(parts), refresh=False)
            self.bar.refresh()
            return
        now = time.monotonic()
        line = f"{label}: " + ", ".join([*parts, f"{_elapsed(now - self.start)} elapsed"])
        if label != self.label or now - self.last_line >= self.interval:
            print(line, file=sys.stderr, flush=True)
            self.label, self.last_line, self.pending = label, now, None
        else:
            self.pending = line

    def note(self, text: str) -> None:
        """A message between updates (e.g. that a run resumes)."""
        if self.bar is not None:
            self.bar.write(text, file=sys.stderr)
        else:
            print(text, file=sys.stderr, flush=True)

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.bar is not None:
            self.bar.close()
        elif self.pending is not None:
            print(self.pending, file=sys.stderr, flush=True)


def _run_collect(args: argparse.Namespace) -> int:
    from envs.collect import CollectConfig, collect

    config = load_config(CollectConfig, args.config, args.overrides)
    with Progress("collect") as progress:
        summary = collect(config, progress=progress.update)
    from worldmodel.dataset import TrajectoryDataset

    summary["dataset_summary"] = TrajectoryDataset.open(summary["dataset"]).summary()
    print(json.dumps(summary, indent=2, default=str))
    return 0


def _run_train_wm(args: argparse.Namespace) -> int:
    from worldmodel import distributed
    from worldmodel.trainer import TrainConfig, Trainer

    config = load_config(TrainConfig, args.config, args.overrides)
    # Under torchrun every rank runs this; only rank 0 shows progress and prints the summary.
    main = distributed.is_main()
    with Progress("train-wm") if main else contextlib.nullcontext() as progress:
        trainer = Trainer(config, progress=progress.update if main else None)
        if trainer.resume_if_possible() and main:
            progress.note(f"resuming {config.run_dir} at iteration {trainer.iteration}")
        metrics = trainer.fit()
    if main:
        keys = ("world_model/val_rmse_mean", "world_model/cumulative_rollout_steps", "world_model/wall_time_s")
        print(json.dumps({key: metrics.get(key) for key in keys}, indent=2))
    return 0


def _run_dataset_io(args: argparse.Namespace) -> int:
    """``export-dataset`` and ``import-dataset``: one config and one function each, the same output."""
    from envs import dataset_io

    schema, convert = {
        "export-dataset": (dataset_io.ExportConfig, dataset_io.export_dataset),
        "import-dataset": (dataset_io.ImportConfig, dataset_io.import_dataset),
    }[args.command]
    summary = convert(load_config(schema, args.config, args.overrides))
    if summary["note"]:
        print(f"mopo {args.command}: {summary['note']}", file=sys.stderr)
    print(json.dumps(summary, indent=2, default=str))
    return 0


def _run_tasks(args: argparse.Namespace) -> int:
    from envs.task import describe_tasks

    for task in describe_tasks():
        print(
            f"{task['name']:<14} state {task['state_dim']:>3}  action {task['action_dim']:>3}  "
            f"{task['class_path']}  ({task['source']})"
        )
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
    with Progress("calibrate") as progress:
        entry = calibrate(config, progress=progress.update)
    print(json.dumps({"output": config.output, "thresholds": entry["thresholds"]}, indent=2))
    return 0


def _run_train_policy(args: argparse.Namespace) -> int:
    from mopo.train import MopoConfig, train_policy

    config = load_config(MopoConfig, args.config, args.overrides)
    with Progress("train-policy") as progress:
        summary = train_policy(config, progress=progress.update)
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
    with Progress("sweep") as progress:
        result = run_sweep(sweep, cell, progress=progress.update)
    print(Path(result["report"]["table"]).read_text())
    print(json.dumps(result["report"], indent=2))
    return 0


def _run_pipeline(args: argparse.Namespace) -> int:
    from mopo.pipeline import PipelineConfig, run_pipeline

    config = load_config(PipelineConfig, args.config, args.overrides)
    with Progress("pipeline") as progress:
        summary = run_pipeline(config, progress=lambda stage, info: progress.update(info, stage))
    print(Path(summary["report"]).read_text())
    print(json.dumps({"report": summary["report"], "timings": summary["timings"]}, indent=2))
    return 0


def _run_compare(args: argparse.Namespace) -> int:
    from mopo.compare import CompareConfig, run_compare

    config = load_config(CompareConfig, args.config, args.overrides)
    with Progress("compare") as progress:
        result = run_compare(config, progress=progress.update)
    print(result["table"])
    print(result["verdict"])
    print(json.dumps(result["files"], indent=2))
    return 0


def _run_film(args: argparse.Namespace) -> int:
    from mopo.film import FilmConfig, make_film  # first: it selects the offscreen GL backend before mujoco loads

    summary = make_film(load_config(FilmConfig, args.config, args.overrides))
    keys = ("png", "video", "json", "start_row", "horizons", "joint_rmse")
    print(json.dumps({key: summary[key] for key in keys if key in summary}, indent=2))
    return 0


COMMANDS: dict[str, tuple[str, Callable[[argparse.Namespace], int]]] = {
    "collect": ("train PPO in the MuJoCo simulator and log every transition into a dataset", _run_collect),
    "export-dataset": ("a dataset as Minari, or as a D4RL-style .npz / .hdf5 file", _run_dataset_io),
    "import-dataset": ("a Minari dataset or a D4RL-style file as a new dataset folder", _run_dataset_io),
    "tasks": ("the registered tasks (built-in and from the mopo_wm.tasks entry points)", _run_tasks),
    "train-wm": ("train an ensemble world model (fixed, adaptive, scripted or RWM-U schedule)", _run_train_wm),
    "eval-wm": ("per-step, 160-step and per-group RMSE of world models, with plots", _run_eval_wm),
    "calibrate": ("anchor@k thresholds from warm-up runs, written to a frozen-thresholds YAML", _run_calibrate),
    "train-policy": ("MOPO-PPO: rsl-rl PPO in the world model on r - lambda * u", _run_train_policy),
    "evaluate": ("a policy in MuJoCo and in imagination from the same held-out starts", _run_evaluate),
    "compare": ("world-model variants x seeds: RMSE, compute to the fixed-32 accuracy, figures, verdict", _run_compare),
    "sweep": ("lambda x seed grid of train-policy + evaluate, resumable, with tables and plots", _run_sweep),
    "pipeline": ("collect -> world model -> lambda sweep -> evaluation -> report, resumable", _run_pipeline),
    "film": ("a world model's open-loop rollout rendered as ANYmal-D poses against the truth (PNG strip)", _run_film),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mopo", description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (help_text, _) in COMMANDS.items():
        command = sub.add_parser(name, help=help_text, description=help_text)
        command.add_argument(
            "--config",
            type=Path,
            action="append",
            default=None,
            help="YAML config (see configs/); repeat to stack files, a later one overriding an earlier one",
        )
        command.add_argument("overrides", nargs="*", help="key=value overrides, e.g. optim.lr=3e-4")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``mopo`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return COMMANDS[args.command][1](args)
    except (
        ConfigError,
        ValueError,
        FileNotFoundError,
        FileExistsError,
        NonFiniteTrainingError,
        CellsFailedError,
    ) as error:
        print(f"mopo {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"mopo {args.command}: interrupted; rerun the same command to resume", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
