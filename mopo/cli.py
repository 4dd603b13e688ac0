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

An error ends as one line naming the key, file or folder and what to do; ``--debug`` shows its traceback instead.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import errno
import json
import math
import os
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

from tqdm import tqdm

from mopo.cells import CellsFailedError
from worldmodel.config import load_config
from worldmodel.errors import ConfigError, NonFiniteTrainingError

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


# What to do about an OSError, by its errno: the one-line message names the file (or the command's outputs) and this.
_OS_ADVICE = {
    errno.ENOSPC: "the disk is full: free space or choose another output folder, then rerun the same command "
    "(finished stages and checkpoints are kept)",
    errno.EDQUOT: "the disk quota is used up: free space or choose another output folder, then rerun the same command",
    errno.EACCES: "permission denied: make it writable (chmod u+w) or choose another output folder",
    errno.EPERM: "operation not permitted: check its permissions or choose another output folder",
    errno.EROFS: "the file system is read-only: choose an output folder on a writable one",
    errno.ENOENT: "no such file or folder: check the path",
    errno.ENOTDIR: "a part of the path is a file, not a folder: check the path",
    errno.EISDIR: "it is a folder where a file was expected: check the path",
}


def check_writable(key: str, path: str | Path) -> None:
    """Checks, before any work, that the output ``path`` (a folder or a file, existing or not) can be written: a
    probe file written and synced in the nearest existing folder on its way up, the one a writer creates it in.

    Raises:
        ConfigError: Naming ``key``, the folder and the reason, if that folder cannot be written (read-only,
            permissions, disk full).
    """
    folder = Path(path).absolute()
    while not folder.exists() and not folder.is_symlink():
        folder = folder.parent
    if not folder.is_dir():
        folder = folder.parent
    try:
        with tempfile.TemporaryFile(dir=folder) as probe:
            probe.write(b"0")
            probe.flush()
            os.fsync(probe.fileno())
    except OSError as error:
        advice = _OS_ADVICE.get(error.errno or 0, error.strerror or "")
        raise ConfigError(f"{key}={path}: cannot write into {folder} ({advice})") from error


def _outputs(args: argparse.Namespace, **paths: str | Path) -> None:
    """Checks that every output of the command (``key=path``) can be written; records them for error messages."""
    args.outputs = {key: str(path) for key, path in paths.items()}
    for key, path in paths.items():
        check_writable(key, path)


def _os_error_line(error: OSError, outputs: dict[str, str]) -> str:
    """One line for an OSError raised by the system: the file (or, for a write that does not know its file, the
    command's outputs), the reason and what to do."""
    advice = _OS_ADVICE.get(error.errno or 0, "")
    reason = f"{error.strerror}; {advice}" if advice else str(error.strerror)
    if error.filename is not None:
        where = f"{error.filename}" + (f" -> {error.filename2}" if error.filename2 is not None else "")
    else:
        where = "writing " + (", ".join(f"{key}={path}" for key, path in outputs.items()) or "an output")
    return f"{where}: {reason}"


# Errors of the input (configs, files, folders) and of the run that the CLI reports as one line with exit code 2.
_INPUT_ERRORS = (ValueError, OSError, NonFiniteTrainingError, CellsFailedError)


def error_line(error: Exception, outputs: dict[str, str] | None = None) -> str:
    """The one-line message of an error: a system OSError as :func:`_os_error_line`, an input error as its own
    message, anything else with its class and a pointer to ``--debug``; newlines of wrapped messages folded."""
    if isinstance(error, OSError) and error.errno is not None and error.strerror:
        text = _os_error_line(error, outputs or {})
    elif isinstance(error, _INPUT_ERRORS):
        text = str(error)
    else:
        text = f"{type(error).__name__}: {error} (unexpected; rerun with --debug for the traceback)"
    return " ".join(text.split())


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
    print(json.dumps({"output": config.output, "thresholds": entry["thresholds"]}, indent=2))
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
    "calibrate": ("anchor@k thresholds from warm-up runs, written to a frozen-thresholds YAML", _run_calibrate),
    "train-policy": ("MOPO-PPO: rsl-rl PPO in the world model on r - lambda * u", _run_train_policy),
    "evaluate": ("a policy in MuJoCo and in imagination from the same held-out starts", _run_evaluate),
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
    to do: exit code 2 for bad input, files and folders (:data:`_INPUT_ERRORS`), 1 for anything unexpected. With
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
        return 2 if isinstance(error, _INPUT_ERRORS) else 1


if __name__ == "__main__":
    sys.exit(main())
