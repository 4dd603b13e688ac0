"""``mopo reward-replay``: is the reward the imagination computes the one the simulator paid, on the data and on the
world model's predictions?

``mopo reward-replay dataset=<folder> [world_model=<run>]`` writes ``reward_replay.json`` and the Markdown tables of
:func:`replay_table` beside it (``reward_replay.md``):

- ``data`` (:func:`mopo.diagnostics.replay_data.replay_dataset`): the task's reward and each named term recomputed from
  the dataset's recorded states, actions and contacts, against the reward the simulator recorded for the same steps (row
  by row) and against the collection's log of each term's mean (``behaviour.jsonl``). A mismatch here is a reward or
  context the imagination gets wrong even with a perfect model;
- ``world_model`` (:func:`mopo.diagnostics.replay_model.replay_world_model`, with ``world_model=``): the same terms on
  the model's open-loop predictions of the recorded actions from real histories, against the data replay per band of
  forecast
  steps: the model's error in reward units.

What a dataset does not record (the context a task draws, ANYmal's velocity command) is drawn as the imagination
draws it; the report names it and the terms that read it, and does not compare those with the recorded reward.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from envs.tasks.task import check_dataset_fits, make_task
from mopo.diagnostics.replay_data import replay_dataset
from mopo.diagnostics.replay_model import replay_world_model
from mopo.evaluation.backend_comparison import json_safe
from mopo.imagination.data import load_imagination_data
from mopo.policy.evaluate import table_number
from worldmodel.base.config import to_dict
from worldmodel.base.errors import ConfigError
from worldmodel.base.io import atomic_write_json, atomic_write_text, provenance, resolve_device, seed_everything
from worldmodel.base.ranges import bounded, check_ranges
from worldmodel.data.dataset import TrajectoryDataset
from worldmodel.data.format import DatasetError
from worldmodel.run.checkpoint import load_world_model


@dataclass
class ReplayConfig:
    """``mopo reward-replay dataset=<folder> [world_model=<run or checkpoint.pt>] [steps=[1,8,32,160]] ...``."""

    dataset: str = ""
    """Dataset folder (format 2: rewards stored); empty takes the world model's."""
    world_model: str = ""
    """World-model run folder or checkpoint whose open-loop predictions are rewarded too; empty: the data only."""
    steps: list[int] = bounded([1, 8, 32, 160], low=1, nonempty=True)
    """Last forecast step of each band (ascending): ``[1, 8, 32, 160]`` pools step 1, 2-8, 9-32 and 33-160."""
    split: Literal["val", "train"] = "val"
    """Segments of the world model's split whose windows are rolled out (held-out validation by default)."""
    max_windows: int = bounded(512, low=1)
    """Windows rolled out at most (a seeded subset of the split's)."""
    batch_size: int = bounded(256, low=1)
    """Windows per rollout batch."""
    seed: int = bounded(0, low=0)
    """Seeds the drawn context (commands) and the window subset."""
    device: str = "auto"
    """Device of the world model (``auto``, ``cpu``, ``cuda[:i]``); the data replay runs on the CPU."""
    out: str = ""
    """Result JSON; empty writes ``reward_replay.json`` in the world model's run folder, or beside the dataset folder
    without one. The tables go beside it, with the suffix ``.md``."""

    def __post_init__(self) -> None:
        check_ranges(self)
        if self.steps != sorted(set(self.steps)):
            raise ConfigError(
                f"reward-replay: steps={self.steps} must be distinct forecast steps in ascending order; "
                "pass e.g. steps=[1,8,32,160]"
            )
        if self.split not in ("val", "train"):
            raise ConfigError(f"reward-replay: split must be 'val' or 'train', got {self.split!r}")


def output_path(config: ReplayConfig) -> Path:
    """Where :func:`replay_rewards` writes its JSON (``config.out``, else its default)."""
    if config.out:
        return Path(config.out)
    if config.world_model:
        run = Path(config.world_model)
        return (run.parent if run.suffix == ".pt" else run) / "reward_replay.json"
    return Path(config.dataset).parent / "reward_replay.json"


def replay_rewards(config: ReplayConfig) -> dict[str, Any]:
    """Runs ``mopo reward-replay`` (module docstring) and writes the JSON and the tables (atomically).

    Returns:
        The report: ``dataset``, ``task``, ``data``, ``world_model`` (None without one), ``provenance`` and ``out``.

    Raises:
        ConfigError: If neither a dataset nor a world model is given, or the model does not fit the task.
        DatasetError: If the dataset is missing, damaged, of another task, or stores no rewards.
    """
    if not config.dataset and not config.world_model:
        raise ConfigError("reward-replay: dataset and world_model are empty; pass dataset=<folder> [world_model=<run>]")
    seed_everything(config.seed)
    device = resolve_device(config.device)
    world_model = load_world_model(config.world_model, device) if config.world_model else None
    data = None
    if world_model is not None:
        data = load_imagination_data(world_model, device, config.dataset or None)
        dataset = data.dataset
    else:
        dataset = TrajectoryDataset.open(config.dataset)
    if dataset.rewards is None:
        raise DatasetError(
            f"reward-replay: dataset {dataset.path} stores no rewards (format 1); replay needs a dataset of mopo "
            "collect (format 2) or one imported with its rewards"
        )
    task = make_task(dataset.meta.task)
    check_dataset_fits(task, dataset.meta, dataset.path)
    report: dict[str, Any] = {
        "dataset": str(dataset.path),
        "task": task.name,
        "data": replay_dataset(dataset, task, config.seed),
        "world_model": None,
    }
    if world_model is not None and data is not None:
        report["world_model"] = replay_world_model(
            world_model, data, task, config.steps, config.split, config.max_windows, config.batch_size, config.seed
        )
    report["provenance"] = provenance(to_dict(config), seed=config.seed)
    report = json_safe(report)
    out = output_path(config)
    atomic_write_json(out, report)
    atomic_write_text(out.with_suffix(".md"), replay_table(report))
    return {**report, "out": str(out)}


def replay_table(report: dict[str, Any]) -> str:
    """The Markdown of a report: the data replay's table and, with a world model, the per-band tables."""
    data = report["data"]
    drawn = data["drawn_context"]
    lines = [
        f"Reward replay of `{report['dataset']}` (task `{report['task']}`): {data['transitions']} transitions in "
        f"{data['episodes']} episodes ({data['continued_segments']} segments continued across a cut).",
        "",
    ]
    if drawn:
        lines += [f"Not recorded, drawn as the imagination draws it: {drawn}; the terms that read it are marked.", ""]
    total = data["total"]
    if total["replayable"]:
        correlation, error = table_number(total["correlation"]), table_number(total["relative_error"])
        versus = f"row by row: corr {correlation}, rel. error {error}"
    else:
        versus = "not compared (reads the drawn context)"
    lines += [
        "| reward | replayed mean | recorded mean | simulator log mean | replayed against the simulator |",
        "|---|---|---|---|---|",
        f"| total | {table_number(total['replayed_mean'])} | {table_number(total['recorded_mean'])} | "
        f"{table_number(total['simulator_log_mean'])} | {versus} |",
    ]
    for name, term in data["terms"].items():
        if not term["replayable"]:
            versus = "not replayable (reads the drawn context)"
        elif term["relative_error_of_mean"] is None:
            versus = "no log of it"
        else:
            versus = f"mean: rel. error {table_number(term['relative_error_of_mean'])}"
        means = f"{table_number(term['replayed_mean'])} | | {table_number(term['simulator_log_mean'])}"
        lines.append(f"| {name} | {means} | {versus} |")
    verdict = {True: "agrees", False: "DISAGREES", None: "nothing to check it against"}[data["agrees"]]
    failed = [name for name, passed in data["checks"].items() if not passed]
    lines += ["", f"The data replay {verdict}" + (f": {', '.join(failed)}." if failed else "."), ""]
    if report["world_model"] is not None:
        lines += _model_tables(report["world_model"])
    return "\n".join(lines)


def _model_tables(model: dict[str, Any]) -> list[str]:
    """The world model's bands: totals against the data replay (and the recorded reward), then each term's error."""
    bands = model["bands"]
    names = [
        str(band["first_step"]) + (f"–{band['last_step']}" if band["last_step"] > band["first_step"] else "")
        for band in bands
    ]
    lines = [
        f"Reward on the open-loop predictions of `{model['run']}` ({model['windows']} {model['split']} windows, "
        f"history {model['history']}, the data's actions), against the data replay with the same context:",
        "",
        "| steps | samples | predicted mean | data mean | corr | rel. error | vs recorded: corr | rel. error |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, band in zip(names, bands, strict=True):
        total, recorded = band["total"], band["total_vs_recorded"] or {}
        values = [total["predicted_mean"], total["data_mean"], total["correlation"], total["relative_error"]]
        values += [recorded.get("correlation"), recorded.get("relative_error")]
        lines.append(f"| {name} | {band['samples']} | {' | '.join(table_number(value) for value in values)} |")
    if model["left_out_steps"]:
        lines += ["", f"Left out (no {model['split']} segment is that long): steps {model['left_out_steps']}."]
    lines += ["", f"| term: rel. error against the data replay | {' | '.join(names)} |", "|---|" + "---|" * len(names)]
    for term in bands[0]["terms"]:
        cells = " | ".join(table_number(band["terms"][term]["relative_error"]) for band in bands)
        lines.append(f"| {term} | {cells} |")
    return [*lines, ""]
