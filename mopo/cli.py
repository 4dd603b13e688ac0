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
    mopo evaluate policy=runs/collect/ant/ppo_final.pt world_model=runs/wm/ant_adaptive_quick
    mopo reward-replay dataset=runs/collect/ant/dataset world_model=runs/wm/ant_adaptive_quick
    mopo sweep --config configs/ant/sweep_quick.yaml lambdas=[0,1,5] seeds=1
    mopo pipeline --config configs/ant/quick.yaml

An error ends as one line naming the key, file or folder and what to do; ``--debug`` shows its traceback instead.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import NoReturn

from mopo.cli_errors import INPUT_ERRORS, check_writable, error_line
from mopo.progress import Progress
from worldmodel.config import load_config


def _outputs(args: argparse.Namespace, **paths: str | Path) -> None:
    """Checks that every output of the command (``key=path``) can be written; records them for error messages."""
    args.outputs = {key: str(path) for key, path in paths.items()}
    for key, path in paths.items():
        check_writable(key, path)


def _run_collect(args: argparse.Namespace) -> int:
    from envs.collect import CollectConfig, collect

    config = load_config(CollectConfig, args.config, args.overrides)
    _outputs(args, out_dir=config.out_dir)
    with Progress("collect") as progress:
        summary = collect(config, progress=progress.update)
    from worldmodel.dataset import TrajectoryDataset

    summary["dataset_summary"] = TrajectoryDataset.open(summary["dataset"]).summary()
    print(json.dumps(summary, indent=2, default=str))
    return 0


def _run_train_wm(args: argparse.Namespace) -> int:
    from worldmodel import distributed
    from worldmodel.train_config import TrainConfig
    from worldmodel.trainer import Trainer

    config = load_config(TrainConfig, args.config, args.overrides)
    _outputs(args, run_dir=config.run_dir)
    _check_dataset_task(config.data.path)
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


def _check_dataset_task(path: str) -> None:
    """Refuses a dataset whose meta.json names a known task it does not fit (before any training), here because
    ``worldmodel`` knows no tasks; a dataset of a task that is not installed trains on its own dims."""
    from envs.task import check_dataset_fits, task_class, task_names
    from worldmodel.dataset import TrajectoryDataset

    meta = TrajectoryDataset.open(path, verify=False).meta
    if meta.task in task_names():
        check_dataset_fits(task_class(meta.task), meta, path)


def _run_dataset_io(args: argparse.Namespace) -> int:
    """``export-dataset`` and ``import-dataset``: one config and one function each, the same output."""
    from envs import dataset_io

    schema, convert = {
        "export-dataset": (dataset_io.ExportConfig, dataset_io.export_dataset),
        "import-dataset": (dataset_io.ImportConfig, dataset_io.import_dataset),
    }[args.command]
    config = load_config(schema, args.config, args.overrides)
    if args.command == "import-dataset":
        _outputs(args, out=config.out)
    elif config.format != "minari":  # a Minari export writes into Minari's own root
        _outputs(args, path=config.path)
    summary = convert(config)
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
    _outputs(args, out=config.out)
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
    _outputs(args, output=config.output, run_dir=config.run_dir)
    with Progress("calibrate") as progress:
        entry = calibrate(config, progress=progress.update)
    summary = {"output": config.output, "thresholds": entry["thresholds"]}
    if "conformal" in entry:  # the conformal thresholds with their coverage on held-out validation windows
        summary["conformal"] = {key: value for key, value in entry["conformal"].items() if key != "per_run"}
    print(json.dumps(summary, indent=2))
    return 0


def _run_train_policy(args: argparse.Namespace) -> int:
    from mopo.mopo_config import MopoConfig
    from mopo.train import train_policy

    config = load_config(MopoConfig, args.config, args.overrides)
    _outputs(args, run_dir=config.run_dir)
    with Progress("train-policy") as progress:
        summary = train_policy(config, progress=progress.update)
    print(json.dumps(summary, indent=2, default=str))
    return 0


def _run_evaluate(args: argparse.Namespace) -> int:
    from mopo.evaluate import evaluate_policy, load_evaluate_config

    config = load_evaluate_config(args.config, args.overrides)
    _outputs(args, out=config.out or config.policy)
    report = evaluate_policy(config)
    keys = ("imagined", "simulated", "gap")
    print(json.dumps({"out": report["out"], **{key: report[key] for key in keys}}, indent=2, default=str))
    return 0


def _run_reward_replay(args: argparse.Namespace) -> int:
    from mopo.reward_replay import ReplayConfig, output_path, replay_rewards

    config = load_config(ReplayConfig, args.config, args.overrides)
    _outputs(args, out=output_path(config))
    report = replay_rewards(config)
    print(Path(report["out"]).with_suffix(".md").read_text())
    print(json.dumps({"out": report["out"], "data agrees": report["data"]["agrees"]}, indent=2))
    return 0


def _run_sweep(args: argparse.Namespace) -> int:
    from mopo.sweep import load_sweep_config, run_sweep

    sweep, cell = load_sweep_config(args.config, args.overrides)
    _outputs(args, sweep_dir=sweep.sweep_dir)
    with Progress("sweep") as progress:
        result = run_sweep(sweep, cell, progress=progress.update)
    print(Path(result["report"]["table"]).read_text())
    print(json.dumps(result["report"], indent=2))
    return 0


def _run_pipeline(args: argparse.Namespace) -> int:
    from mopo.pipeline import PipelineConfig, run_pipeline

    config = load_config(PipelineConfig, args.config, args.overrides)
    _outputs(args, out=config.out)
    with Progress("pipeline") as progress:
        summary = run_pipeline(config, progress=lambda stage, info: progress.update(info, stage))
    print(Path(summary["report"]).read_text())
    print(json.dumps({"report": summary["report"], "timings": summary["timings"]}, indent=2))
    return 0


def _run_compare(args: argparse.Namespace) -> int:
    from mopo.compare import CompareConfig, run_compare

    config = load_config(CompareConfig, args.config, args.overrides)
    _outputs(args, out=config.out)
    with Progress("compare") as progress:
        result = run_compare(config, progress=progress.update)
    print(result["table"])
    print(result["verdict"])
    print(json.dumps(result["files"], indent=2))
    return 0


def _run_film(args: argparse.Namespace) -> int:
    from mopo.film import FilmConfig, make_film  # first: it selects the offscreen GL backend before mujoco loads

    config = load_config(FilmConfig, args.config, args.overrides)
    _outputs(args, out=config.out or config.world_model)
    summary = make_film(config)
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
    "calibrate": ("anchor@k (with alpha=, also conformal) thresholds from warm-up runs, into a YAML", _run_calibrate),
    "train-policy": ("MOPO-PPO: rsl-rl PPO in the world model on r - lambda * u", _run_train_policy),
    "evaluate": (
        "a policy (or a collection's PPO checkpoint) in MuJoCo and in imagination from the same held-out starts",
        _run_evaluate,
    ),
    "reward-replay": (
        "the task reward recomputed from a dataset, and on a world model's predictions, against the recorded one",
        _run_reward_replay,
    ),
    "compare": ("world-model variants x seeds: RMSE, compute to the fixed-32 accuracy, figures, verdict", _run_compare),
    "sweep": ("lambda x seed grid of train-policy + evaluate, resumable, with tables and plots", _run_sweep),
    "pipeline": ("collect -> world model -> lambda sweep -> evaluation -> report, resumable", _run_pipeline),
    "film": ("a world model's open-loop rollout rendered as ANYmal-D poses against the truth (PNG strip)", _run_film),
}


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line (the error and where to find the usage)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}; see {self.prog} --help\n")


DEBUG_HELP = "on an error, show the full traceback instead of the one-line message"


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="mopo", description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    parser.add_argument("--debug", action="store_true", help=DEBUG_HELP)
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
        # SUPPRESS: an absent flag leaves the top-level parser's value (``mopo --debug train-wm`` works too)
        command.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help=DEBUG_HELP)
        command.add_argument("overrides", nargs="*", help="key=value overrides, e.g. optim.lr=3e-4")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``mopo`` console script.

    Every error ends as one line on stderr, ``mopo <command>: error: ...``, naming the key, file or folder and what
    to do: exit code 2 for bad input, files and folders (:data:`INPUT_ERRORS`), 1 for anything unexpected. With
    ``--debug`` the error propagates with its traceback.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return COMMANDS[args.command][1](args)
    except KeyboardInterrupt:
        print(f"mopo {args.command}: interrupted; rerun the same command to resume", file=sys.stderr)
        return 130
    except Exception as error:
        if args.debug:
            raise
        print(f"mopo {args.command}: error: {error_line(error, getattr(args, 'outputs', None))}", file=sys.stderr)
        return 2 if isinstance(error, INPUT_ERRORS) else 1


if __name__ == "__main__":
    sys.exit(main())
