"""World-model training schedules side by side (paper, Results: Table "results", Fig. "fixed32_anchor2";
Appendix "Compute savings").

``mopo compare --config configs/ant/compare_quick.yaml`` trains every variant (``mopo train-wm`` configs stacked in
order, :class:`~mopo.experiments.variants.Variant`; the first is the reference, fixed-32) for every seed, evaluates the
32-step and the long-horizon open-loop RMSE on validation data, and finds the cumulative rollout steps, FLOPs and wall
time at which each run first reaches the reference's final validation RMSE (mean over the forecast steps, same seed). A
cell (variant x seed) lives in ``<out>/<variant name>_seed<seed>`` and trains with the overrides ``seed=<s>
run_dir=<dir> log.tensorboard=false``. The command is resumable cell by cell: a cell with its ``cell.json``, or with
a checkpoint at its last iteration, is read back from its files without a :class:`~worldmodel.training.trainer.Trainer`
(so a config edited since is no obstacle; the changed keys are recorded); an unfinished cell resumes from its
checkpoint.

Outputs in ``<out>/``: ``compare.md`` (the table per variant, every variant against the reference paired by seed,
and a verdict computed from them, :mod:`mopo.reports.compare_summary`), ``compare.csv`` (one row per cell),
``compare.json`` (every cell's record) and the figures of :func:`mopo.reports.compare_figures.write_figures`.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mopo.experiments.cells import CellJob, CellsConfig, run_cells
from mopo.experiments.variants import VariantSpec, as_variant
from mopo.reports.compare_figures import write_figures
from mopo.reports.compare_summary import markdown_table, summarize, verdict
from worldmodel.base.config import changed_keys, load_config, to_dict, upgrade
from worldmodel.base.errors import ConfigError
from worldmodel.base.io import atomic_write_json, atomic_write_text, resolve_device
from worldmodel.base.lock import FolderLock
from worldmodel.base.metrics import read_jsonl
from worldmodel.base.ranges import bounded
from worldmodel.evaluation.evaluate import EvalConfig, evaluate_run
from worldmodel.run.checkpoint import load_checkpoint, load_world_model
from worldmodel.run.train_config import RESUMABLE_CHANGES, TrainConfig
from worldmodel.training.trainer import Trainer

ProgressCallback = Callable[[dict[str, Any]], None]
"""Receives ``{"cell", "cells", "variant", "seed", "status"}``, merged with the trainer's own progress while a
cell trains."""


@dataclass
class CompareConfig(CellsConfig):
    """``mopo compare --config configs/ant/compare_quick.yaml [key=value ...]``; where the cells run is
    :class:`~mopo.experiments.cells.CellsConfig`'s part."""

    variants: list[VariantSpec] = field(default_factory=list)
    """The world-model variants (:data:`VariantSpec`); the first is the reference (fixed-32) every other one is
    measured against."""
    seeds: int = bounded(3, low=1)
    """Seeds 0 .. seeds-1 of every variant."""
    out: str = "runs/compare/ant_quick"
    """Folder of the cells and of compare.md, compare.csv, compare.json and the figures."""
    overrides: list[str] = field(default_factory=list)
    """``key=value`` overrides applied to every variant (e.g. ``data.path=...``)."""
    max_eval_windows: int = bounded(1024, low=0)
    """Validation windows of the final evaluation at each horizon (0 = all)."""
    long_horizon: int = bounded(160, low=0)
    """Open-loop steps of the long-horizon RMSE (the MOPO imagination depth; 0 skips it)."""
    torch_threads: int = bounded(0, low=0)
    """CPU threads for torch during evaluation and for variants whose own ``torch_threads`` is 0; 0 keeps torch's
    default."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.variants:
            raise ConfigError("compare.variants is empty; list train-wm configs, the fixed-32 reference first")
        names = [as_variant(spec).name for spec in self.variants]
        if len(set(names)) != len(names):
            raise ConfigError(
                f"compare.variants: two variants share a file name or a name ({names}), which names their cells; "
                "give one of them a name:"
            )


@dataclass(frozen=True)
class Cell:
    """One training run of the comparison.

    Attributes:
        variant: Name in the table (:attr:`Variant.name`).
        config: ``mopo train-wm`` config files, stacked in order.
        seed: Training seed.
        run_dir: The run's folder.
        overrides: ``key=value`` overrides applied before the cell's own seed, run_dir and logging.
    """

    variant: str
    config: tuple[str, ...]
    seed: int
    run_dir: Path
    overrides: tuple[str, ...] = ()

    def train_config(self) -> TrainConfig:
        """The cell's training config: the variant's YAML, its overrides, then its seed, run_dir and no TensorBoard
        (the overrides of ``benchmarks/wm_compare.py`` before it, so that its runs read back as cells)."""
        cell = [f"seed={self.seed}", f"run_dir={self.run_dir}", "log.tensorboard=false"]
        return load_config(TrainConfig, self.config, [*self.overrides, *cell])


def plan_cells(config: CompareConfig) -> list[Cell]:
    """Every (variant, seed) of the config, variant-major, in ``<out>/<variant name>_seed<seed>``."""
    out = Path(config.out)
    variants = [as_variant(spec) for spec in config.variants]
    return [
        Cell(v.name, tuple(v.files), seed, out / f"{v.name}_seed{seed}", (*v.overrides, *config.overrides))
        for v in variants
        for seed in range(config.seeds)
    ]


def run_compare(config: CompareConfig, progress: ProgressCallback | None = None) -> dict[str, Any]:
    """Trains (or reads back) every cell and writes the outputs into ``config.out``; returns their summary."""
    if config.torch_threads > 0:
        torch.set_num_threads(config.torch_threads)
    return compare_cells(
        plan_cells(config), config.out, config.max_eval_windows, config.long_horizon, progress, engine=config
    )


def compare_cells(
    cells: list[Cell],
    out: str | Path,
    max_eval_windows: int = 1024,
    long_horizon: int = 160,
    progress: ProgressCallback | None = None,
    engine: CellsConfig | None = None,
) -> dict[str, Any]:
    """Runs the given cells (:func:`comparison_jobs`) on ``engine``'s backend (None: local) and writes compare.md,
    compare.csv, compare.json and the figures into ``out`` (:func:`write_comparison`). ``out`` is locked while the
    cells run and the outputs are written (:class:`~worldmodel.base.lock.FolderLock`); each cell's training locks its
    own run folder.

    Returns:
        ``{"cells": [...], "summary": [...], "table": str, "verdict": str, "files": {name: path}}``.

    Raises:
        ConfigError: If a variant lacks a seed of the reference.
        FolderLockedError: If another process writes into ``out``.
    """
    jobs = comparison_jobs(cells, max_eval_windows, long_horizon)
    with FolderLock(out, "compare"):
        return write_comparison(run_cells(jobs, engine or CellsConfig(), progress), Path(out))


def comparison_jobs(cells: list[Cell], max_eval_windows: int = 1024, long_horizon: int = 160) -> list[CellJob]:
    """The cell engine's jobs of the given cells (the first variant is the reference; every variant needs each seed
    of the reference), each named by its run folder.

    Raises:
        ConfigError: If a variant lacks a seed of the reference.
    """
    reference = cells[0].variant
    seeds = {cell.variant: set() for cell in cells}
    for cell in cells:
        seeds[cell.variant].add(cell.seed)
    for variant, found in seeds.items():
        if not seeds[reference] <= found:
            raise ConfigError(f"compare: variant {variant} lacks seeds {sorted(seeds[reference] - found)}")
    settings = {"max_windows": max_eval_windows, "long_horizon": long_horizon}
    return [
        CellJob(str(cell.run_dir), {"variant": cell.variant, "seed": cell.seed}, run_cell, (cell, settings))
        for cell in cells
    ]


def write_comparison(records: list[dict[str, Any]], out: Path) -> dict[str, Any]:
    """Adds the reach columns to the cells' records (in the order of their jobs: the reference's first) and writes
    compare.md, compare.csv, compare.json and the figures into ``out``; returns :func:`compare_cells`'s result."""
    reference = records[0]["variant"]
    rows = {record["run_dir"]: load_rows(record["run_dir"], record["iteration"]) for record in records}
    targets = {r["seed"]: r["final_val_rmse"] for r in records if r["variant"] == reference}
    for record in records:
        record.update(reach(rows[record["run_dir"]], targets[record["seed"]]))
    summary = summarize(records)
    table, text = markdown_table(summary), verdict(summary)
    figures = write_figures(records, rows, out)
    files = {
        "md": atomic_write_text(out / "compare.md", f"{table}\n{text}\n"),
        "csv": atomic_write_text(out / "compare.csv", cells_csv(records)),
        "json": atomic_write_json(out / "compare.json", {"cells": records, "summary": summary, "verdict": text}),
        **figures,
    }
    return {
        "cells": records,
        "summary": summary,
        "table": table,
        "verdict": text,
        "files": {name: str(path) for name, path in files.items()},
    }


def run_cell(cell: Cell, settings: dict[str, int], progress: ProgressCallback | None = None) -> dict[str, Any]:
    """Reads back a finished cell or trains (resumes) it, then evaluates it once; returns its record.

    The record (``cell.json``) holds the final evaluation, the run's totals from ``metrics.jsonl``, the resolved
    schedule and the config it trained with; ``config_changes`` lists the keys the current config changed since
    (beyond those a resume may change), and ``status`` says what this call did: ``read``, ``evaluated`` or
    ``trained``.
    """
    config = cell.train_config()
    total = config.truncation.iterations
    record_path = cell.run_dir / "cell.json"
    if record_path.is_file():
        record = json.loads(record_path.read_text())
        if record.get("iteration", 0) >= total and record.get("eval") == settings:
            if progress is not None:
                progress({"status": "read back"})
            changes = changed_keys(upgrade(TrainConfig, record["trained_config"]), to_dict(config), RESUMABLE_CHANGES)
            return {**record, "config_changes": changes, "status": "read"}
    checkpoint = cell.run_dir / "checkpoint.pt"
    state = load_checkpoint(checkpoint) if checkpoint.is_file() else None
    status = "evaluated"
    if state is None or state["iteration"] < total:
        if progress is not None:
            progress({"status": "training"})
        trainer = Trainer(config, progress=progress)
        trainer.resume_if_possible()
        trainer.fit()
        state, status = load_checkpoint(checkpoint), "trained"
    if progress is not None:
        progress({"status": "evaluating"})
    record = evaluate_cell(cell, config, state, settings)
    atomic_write_json(record_path, record)
    return {**record, "status": status}


def evaluate_cell(cell: Cell, config: TrainConfig, state: dict[str, Any], settings: dict[str, int]) -> dict[str, Any]:
    """The record of a finished cell: final evaluation on the cell's data, totals and schedule from its files."""
    device = resolve_device(config.device)
    loaded = load_world_model(cell.run_dir, device)
    evaluation = evaluate_run(
        loaded,
        EvalConfig(runs=[str(cell.run_dir)], data_path=config.data.path, seed=config.seed, **settings),
        device,
    )
    iteration = int(state["iteration"])
    rows = load_rows(cell.run_dir, iteration)
    last = rows[-1]
    schedule = state["resolved_schedule"]
    threshold = state.get("threshold") or {}
    main = [row["world_model/rollout_length"] for row in rows if row.get("world_model/phase") == 2]
    long = evaluation.get("long") or {}
    return {
        "variant": cell.variant,
        "config": cell.config,
        "seed": cell.seed,
        "run_dir": str(cell.run_dir),
        "iteration": iteration,
        "eval": settings,
        "mode": schedule["mode"],
        "h_max": schedule.get("h_max") or state["config"]["data"]["forecast"],
        "threshold": schedule.get("threshold") if schedule["mode"] == "adaptive" else None,
        "anchor": schedule.get("anchor"),
        "threshold_rule": threshold.get("rule"),
        "alpha": threshold.get("alpha"),
        "horizon": len(evaluation["short"]["rmse"]),
        "long_horizon": len(long.get("rmse", [])),
        "rmse_short": evaluation["short"]["rmse_mean"],
        "rmse_short_per_step": evaluation["short"]["rmse"],
        "rmse_long": long.get("rmse_mean"),
        "long_windows": long.get("windows", 0),
        "final_val_rmse": last_validated(rows)["world_model/val_rmse_mean"],
        "rollout_steps": last["world_model/cumulative_rollout_steps"],
        "flops": last["world_model/cumulative_flops"],
        "wall_s": last["world_model/wall_time_s"],
        "main_rollout_length": float(np.mean(main)) if main else None,
        "config_changes": changed_keys(state["config"], to_dict(config), RESUMABLE_CHANGES),
        "trained_config": state["config"],
    }


def load_rows(run_dir: str | Path, iteration: int) -> list[dict[str, Any]]:
    """The rows of a run's ``metrics.jsonl`` up to ``iteration`` (a killed run may have logged a few more).

    Raises:
        ConfigError: If the file is missing or holds no row.
    """
    path = Path(run_dir) / "metrics.jsonl"
    rows = [row for row in read_jsonl(path) if row["step"] <= iteration] if path.is_file() else []
    if not rows:
        raise ConfigError(f"{path} is missing or empty; delete {run_dir} to train that cell again")
    return sorted(rows, key=lambda row: row["step"])


def last_validated(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The last row with a validation RMSE (the trainer always validates at the last iteration)."""
    return [row for row in rows if row.get("world_model/val_rmse_mean") is not None][-1]


def first_reaching(rows: list[dict[str, Any]], target: float) -> dict[str, Any] | None:
    """The first validated row whose mean validation RMSE is at or below ``target``; None if none is."""
    for row in rows:
        value = row.get("world_model/val_rmse_mean")
        if value is not None and value <= target:
            return row
    return None


def reach(rows: list[dict[str, Any]], target: float) -> dict[str, float]:
    """Cumulative rollout steps, FLOPs and wall seconds at :func:`first_reaching` (NaN where never reached)."""
    row = first_reaching(rows, target)
    keys = {"reach_steps": "cumulative_rollout_steps", "reach_flops": "cumulative_flops", "reach_wall_s": "wall_time_s"}
    return {name: float("nan") if row is None else row[f"world_model/{key}"] for name, key in keys.items()}


CSV_COLUMNS = (
    "variant",
    "seed",
    "rmse_short",
    "rmse_long",
    "final_val_rmse",
    "rollout_steps",
    "flops",
    "wall_s",
    "main_rollout_length",
    "reach_steps",
    "reach_flops",
    "reach_wall_s",
    "iteration",
    "run_dir",
)


def cells_csv(records: list[dict[str, Any]]) -> str:
    """CSV text with one row per cell."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=CSV_COLUMNS, extrasaction="ignore")
    writer.writeheader()
    writer.writerows(records)
    return buffer.getvalue()
