"""The end-to-end job: collect → world model (adaptive anchor@2) beside its fixed-32 baseline → λ sweep →
simulator evaluation → report.

``mopo pipeline --config configs/ant/quick.yaml`` runs every stage into one folder and is resumable: a
finished stage is skipped on a rerun (a complete dataset, a world model at its last iteration, compared and
swept cells with their ``cell.json``), an interrupted one continues from its checkpoint. The baseline
(``world_model_baseline/``) trains on the same data with the same seed, and :mod:`mopo.experiments.compare` sets the two
side by side in ``compare/``. With ``backend: processes`` (the quick configs') or ``ray`` the world model, its
baseline and the sweep's cells are cells of one run of the cell engine (:mod:`mopo.experiments.cells`): the two world
models train at once, and each sweep cell starts as soon as a worker is free after the world model it trains in is done,
beside the baseline; the numbers are those of ``backend: local``, which runs the stages one after another. On
every backend the sweep then evaluates the collection's final PPO policy beside every offline policy, in the
pipeline's own process after the cells (:mod:`mopo.diagnostics.yardstick`); ``diagnostics/`` reads those pairs and
replays the rewards (:mod:`mopo.diagnostics.section`). The ``report/`` folder holds what a reader wants: ``report.md``
(the comparison with its verdict first, then dataset, world-model accuracy, the sweep tables, "Diagnostics: model or
optimizer?", timings), the plots of every stage and the exact configs used (``configs/*.yaml``).
"""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml

from envs.collection.collect import CollectConfig, collect
from mopo.diagnostics.section import diagnostics_section, run_diagnostics
from mopo.experiments.cells import CellsConfig, run_cells
from mopo.experiments.compare import Cell, compare_cells, comparison_jobs, write_comparison
from mopo.experiments.sweep import (
    SweepConfig,
    cell_name,
    load_sweep_config,
    run_sweep,
    sweep_folder,
    sweep_jobs,
    sweep_result,
)
from mopo.experiments.variants import Variant, VariantSpec, as_variant
from mopo.policy.mopo_config import MopoConfig
from mopo.reports.report import comparison_section
from worldmodel.base.config import load_config, to_dict
from worldmodel.base.config import replace as replace_config
from worldmodel.base.errors import ConfigError
from worldmodel.base.io import atomic_write_json, atomic_write_text, provenance
from worldmodel.base.lock import FolderLock
from worldmodel.base.ranges import bounded
from worldmodel.data.dataset import TrajectoryDataset
from worldmodel.data.format import DatasetError
from worldmodel.evaluation.evaluate import EvalConfig, evaluate_runs
from worldmodel.run.train_config import TrainConfig
from worldmodel.training.trainer import Trainer

ProgressCallback = Callable[[str, dict[str, Any]], None]
"""Receives ``(stage, info)``: the stage name and that stage's own progress dict."""


def _ant_quick(variant: str) -> Variant:
    """The quick Ant world model of a truncation variant, named as its cells always were."""
    files = ["configs/ant/wm.yaml", f"configs/wm/{variant}.yaml", "configs/ant/wm_quick.yaml"]
    return Variant(f"wm_{variant}_quick", files)


@dataclass
class PipelineConfig(CellsConfig):
    """One end-to-end run; each stage is configured by its own YAML, as with the single commands.

    ``backend``, ``workers``, ``ray_address``, ``cell_cpus``, ``cell_gpus``
    (:class:`~mopo.experiments.cells.CellsConfig`) say where every cell of the job runs, the sweep's included (they
    replace the sweep config's own). With ``processes`` or ``ray``, and a baseline, the world model, its baseline (and
    the further comparison seeds) and the sweep's cells are one grid, as many cells at a time as the workers or Ray's
    CPUs allow, each sweep cell after the world model it trains in; with ``local`` the stages run one after another in
    this process.
    """

    out: str = "runs/pipeline/ant_quick"
    """Folder of every stage (collect/, world_model/, world_model_eval/, sweep/) and of report/."""
    collect: str = "configs/ant/collect.yaml"
    """``mopo collect`` config."""
    collect_overrides: list[str] = field(default_factory=list)
    """``key=value`` overrides of the collect config."""
    world_model: VariantSpec = field(default_factory=lambda: _ant_quick("adaptive"))
    """``mopo train-wm`` config(s) of the paper's method (adaptive anchor@2), named as a comparison variant
    (:data:`mopo.experiments.variants.VariantSpec`: a file, files stacked in order, or ``{name, config}``)."""
    world_model_overrides: list[str] = field(default_factory=list)
    """``key=value`` overrides of the world-model config."""
    baseline_world_model: VariantSpec = field(default_factory=lambda: _ant_quick("fixed32"))
    """``mopo train-wm`` config(s) of the reference the report compares the world model with (fixed-32), trained on
    the same data with the same seed, as ``world_model``; empty skips the comparison."""
    baseline_world_model_overrides: list[str] = field(default_factory=list)
    """``key=value`` overrides of the baseline's config."""
    compare_seeds: int = bounded(1, low=1)
    """Seeds of the comparison, from the world model's own; each further seed trains both models again in
    ``compare/``."""
    sweep: str = "configs/ant/sweep_quick.yaml"
    """``mopo sweep`` config (λ grid, seeds, and the MOPO-PPO run of each cell)."""
    sweep_overrides: list[str] = field(default_factory=list)
    """``key=value`` overrides of the sweep config."""
    long_horizon: int = bounded(160, low=0)
    """Open-loop steps of the world model's long-horizon RMSE (the imagination depth)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("collect", "sweep"):
            if not Path(getattr(self, name)).is_file():
                raise ConfigError(f"pipeline.{name}: config file {getattr(self, name)} does not exist")
        name = as_variant(self.world_model).name  # also checks that its files exist
        if self.baseline_world_model and as_variant(self.baseline_world_model).name == name:
            raise ConfigError(
                f"pipeline: world_model and baseline_world_model share the name {name}, which names them in the "
                "comparison; give one of them a name:"
            )


def _dataset_complete(path: Path) -> bool:
    try:
        return TrajectoryDataset.open(path, verify=False).complete
    except DatasetError:
        return False


class _Timings:
    """Seconds each stage took when it last did work, in ``out/timings.json``; a skipped (finished) stage keeps its
    earlier time."""

    def __init__(self, out: Path) -> None:
        self.file = out / "timings.json"
        self.seconds: dict[str, float] = json.loads(self.file.read_text()) if self.file.exists() else {}

    def record(self, stage: str, start: float, ran: bool = True) -> None:
        """Records the seconds since ``start`` if the stage did work (``ran``); a stage that never did has none."""
        if ran:
            self.seconds[stage] = time.perf_counter() - start
            atomic_write_json(self.file, self.seconds)


def _reporter(progress: ProgressCallback | None, stage: str) -> Callable[[Any], None] | None:
    """One stage's progress callback: its updates (a dict or a dataclass instance) tagged with the stage name."""
    if progress is None:
        return None
    return lambda info: progress(stage, info if isinstance(info, dict) else vars(info))


def run_pipeline(config: PipelineConfig, progress: ProgressCallback | None = None) -> dict[str, Any]:
    """Runs (or resumes) every stage and writes the report; returns the report's summary.

    The pipeline folder is locked for the whole run (:class:`~worldmodel.base.lock.FolderLock`); each stage locks its
    own subfolder as the single command does.

    Raises:
        FolderLockedError: If another process writes into ``config.out``.
    """
    out = Path(config.out)
    with FolderLock(out, "pipeline"):
        timings = _Timings(out)
        dataset_path = out / "collect" / "dataset"
        collect_config = _collect_stage(config, out, timings, progress)
        sweep, cell = _sweep_configs(config, out)
        comparison = sweep_result = None
        if config.baseline_world_model and config.backend != "local":
            # The world model trains as a cell of the grid, so the world-model stage then finds it finished.
            comparison, sweep_result = _grid_stage(config, out, dataset_path, sweep, cell, timings, progress)
        wm_config = _world_model_stage(config, out, dataset_path, timings, progress)
        if config.baseline_world_model and comparison is None:
            comparison = _compare_stage(config, out, dataset_path, timings, progress)
        start = time.perf_counter()
        wm_eval = evaluate_runs(
            EvalConfig(
                runs=[str(out / "world_model")],
                out=str(out / "world_model_eval"),
                long_horizon=config.long_horizon,
                device=wm_config.device,
                seed=wm_config.seed,
            )
        )
        timings.record("world_model_eval_s", start)
        if sweep_result is None:
            sweep_result = _sweep_stage(sweep, cell, timings, progress)
        start = time.perf_counter()
        diagnostics = run_diagnostics(
            out / "diagnostics",
            dataset_path,
            out / "world_model",
            cell,
            sweep_result["cells"],
            sorted({1, 8, 32, config.long_horizon} - {0}),
        )
        timings.record("diagnostics_s", start)
        configs = {
            "collect": to_dict(collect_config),
            "world_model": to_dict(wm_config),
            **({"baseline_world_model": comparison["cells"][0]["trained_config"]} if comparison else {}),
            "sweep": {**to_dict(sweep), **to_dict(cell)},
            "pipeline": to_dict(config),
        }
        window = (wm_config.data.window, wm_config.data.stride)
        return write_report(
            out, configs, dataset_path, window, wm_eval, sweep_result, timings.seconds, comparison, diagnostics
        )


def _collect_stage(
    config: PipelineConfig, out: Path, timings: _Timings, progress: ProgressCallback | None
) -> CollectConfig:
    """Collects into ``out/collect`` unless its dataset is complete; returns the collect config."""
    start = time.perf_counter()
    collect_config = load_config(
        CollectConfig, config.collect, [*config.collect_overrides, f"out_dir={out / 'collect'}", "overwrite=true"]
    )
    ran = not _dataset_complete(out / "collect" / "dataset")
    if ran:
        collect(collect_config, progress=_reporter(progress, "collect"))
    timings.record("collect_s", start, ran)
    return collect_config


def _world_model_stage(
    config: PipelineConfig, out: Path, dataset_path: Path, timings: _Timings, progress: ProgressCallback | None
) -> TrainConfig:
    """Trains (or resumes, or finds finished) the world model in ``out/world_model``; returns its config."""
    start = time.perf_counter()
    world_model = as_variant(config.world_model)
    wm_config = load_config(
        TrainConfig,
        world_model.files,
        [
            *world_model.overrides,
            *config.world_model_overrides,
            f"data.path={dataset_path}",
            f"run_dir={out / 'world_model'}",
        ],
    )
    trainer = Trainer(wm_config, progress=_reporter(progress, "world_model"))
    trainer.resume_if_possible()
    ran = trainer.iteration < trainer.schedule.total_iterations
    trainer.fit()
    timings.record("world_model_s", start, ran)
    return wm_config


def _engine(config: PipelineConfig) -> CellsConfig:
    """Where the job's cells run: the pipeline's own engine keys."""
    return CellsConfig(
        backend=config.backend,
        workers=config.workers,
        ray_address=config.ray_address,
        cell_cpus=config.cell_cpus,
        cell_gpus=config.cell_gpus,
    )


def _comparison_cells(config: PipelineConfig, out: Path, dataset_path: Path) -> list[Cell]:
    """:func:`comparison_cells` from the world model's own seed."""
    world_model = as_variant(config.world_model)
    overrides = [*world_model.overrides, *config.world_model_overrides, f"data.path={dataset_path}"]
    seed = load_config(TrainConfig, world_model.files, overrides).seed
    return comparison_cells(config, out, dataset_path, seed)


def _compare_stage(
    config: PipelineConfig, out: Path, dataset_path: Path, timings: _Timings, progress: ProgressCallback | None
) -> dict[str, Any]:
    """Trains (or reads back) the comparison's cells on ``config``'s backend and compares them in ``out/compare``."""
    start = time.perf_counter()
    comparison = compare_cells(
        _comparison_cells(config, out, dataset_path),
        out / "compare",
        long_horizon=config.long_horizon,
        progress=_reporter(progress, "compare"),
        engine=_engine(config),
    )
    timings.record("compare_s", start, any(cell["status"] != "read" for cell in comparison["cells"]))
    return comparison


def _sweep_configs(config: PipelineConfig, out: Path) -> tuple[SweepConfig, MopoConfig]:
    """The sweep's grid (in ``out/sweep``, on the pipeline's engine) and its cells' MOPO-PPO config (in the world
    model of ``out/world_model``)."""
    sweep, cell = load_sweep_config(
        config.sweep,
        [*config.sweep_overrides, f"world_model={out / 'world_model'}", f"sweep_dir={out / 'sweep'}"],
    )
    engine = _engine(config)
    sweep = replace_config(
        sweep,
        backend=engine.backend,
        workers=engine.workers,
        ray_address=engine.ray_address,
        cell_cpus=engine.cell_cpus,
        cell_gpus=engine.cell_gpus,
    )
    return sweep, cell


def _sweep_unfinished(sweep: SweepConfig) -> bool:
    """Whether some cell of the sweep has no ``cell.json`` yet."""
    return not all(
        (Path(sweep.sweep_dir) / "cells" / cell_name(value, seed) / "cell.json").exists()
        for value in sweep.lambdas
        for seed in range(sweep.seeds)
    )


def _sweep_stage(
    sweep: SweepConfig, cell: MopoConfig, timings: _Timings, progress: ProgressCallback | None
) -> dict[str, Any]:
    """Runs (or reads back) the λ sweep; returns its result."""
    start = time.perf_counter()
    ran = _sweep_unfinished(sweep)
    sweep_result = run_sweep(sweep, cell, progress=_reporter(progress, "sweep"))
    timings.record("sweep_s", start, ran)
    return sweep_result


def _grid_stage(
    config: PipelineConfig,
    out: Path,
    dataset_path: Path,
    sweep: SweepConfig,
    cell: MopoConfig,
    timings: _Timings,
    progress: ProgressCallback | None,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The comparison's world models and the sweep's cells as one grid on the pipeline's engine, each sweep cell
    after the world model it trains in (``out/world_model``), so that it starts beside the baseline; then
    ``compare/`` and ``sweep/`` (its yardsticks in ``sweep/behaviour/``, evaluated here after the cells) are
    written as their own stages write them. Returns the comparison and the sweep's result."""
    start = time.perf_counter()
    models = comparison_jobs(_comparison_cells(config, out, dataset_path), long_horizon=config.long_horizon)
    policies = [replace(job, after=(str(out / "world_model"),)) for job in sweep_jobs(sweep, cell)]
    ran = _sweep_unfinished(sweep)
    with FolderLock(out / "compare", "compare"), sweep_folder(sweep, cell) as sweep_dir:
        records = run_cells([*models, *policies], sweep, _reporter(progress, "world_models_and_sweep"))
        comparison = write_comparison(records[: len(models)], out / "compare")
        result = sweep_result(sweep_dir, records[len(models) :], cell, sweep, _reporter(progress, "sweep"))
    ran = ran or any(record["status"] != "read" for record in comparison["cells"])
    timings.record("world_models_and_sweep_s", start, ran)
    return comparison, result


def comparison_cells(config: PipelineConfig, out: Path, dataset_path: Path, seed: int) -> list[Cell]:
    """The baseline and the world model for each comparison seed: at the world model's own seed they are
    ``world_model_baseline/`` and ``world_model/`` (the one the sweep uses), further seeds train in ``compare/``."""
    data = f"data.path={dataset_path}"
    baseline, world_model = as_variant(config.baseline_world_model), as_variant(config.world_model)
    variants = [
        (baseline, (*baseline.overrides, *config.baseline_world_model_overrides, data), out / "world_model_baseline"),
        (world_model, (*world_model.overrides, *config.world_model_overrides, data), out / "world_model"),
    ]
    return [
        Cell(
            variant.name,
            tuple(variant.files),
            seed + offset,
            run_dir if offset == 0 else out / "compare" / f"{variant.name}_seed{seed + offset}",
            overrides,
        )
        for variant, overrides, run_dir in variants
        for offset in range(config.compare_seeds)
    ]


def write_report(
    out: Path,
    configs: dict[str, dict[str, Any]],
    dataset_path: Path,
    window: tuple[int, int],
    wm_eval: dict[str, Any],
    sweep_result: dict[str, Any],
    timings: dict[str, float],
    comparison: dict[str, Any] | None = None,
    diagnostics: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Gathers tables, plots and configs into ``out/report``; the comparison
    (:func:`mopo.experiments.compare.compare_cells`'s result), when there is one, comes first, the diagnostics
    (:func:`mopo.diagnostics.section.run_diagnostics`'s result) after the sweep."""
    folder = out / "report"
    for name, data in configs.items():
        atomic_write_text(folder / "configs" / f"{name}.yaml", yaml.safe_dump(data, sort_keys=False))
    compare_files = (comparison or {}).get("files", {}).values()
    compare_plots = _copy_plots([Path(path) for path in compare_files if path.endswith(".png")], folder)
    plots = _copy_plots(
        [*sorted((out / "world_model_eval").glob("*.png")), *sorted((out / "sweep").glob("*.png"))], folder
    )
    dataset = TrajectoryDataset.open(dataset_path, verify=False).summary(window=window[0], stride=window[1])
    (run_eval,) = wm_eval["results"].values()
    lines = [
        "# Pipeline report",
        "",
        f"Made {provenance({})['created']} from the configs in `configs/`.",
        "",
        *(comparison_section(comparison, [plot.name for plot in compare_plots]) if comparison else []),
        *_dataset_section(dataset),
        *_world_model_section(run_eval),
        *_sweep_section(sweep_result),
        *(diagnostics_section(diagnostics) if diagnostics else []),
        *["## Time per stage (when it last ran)", "", "| stage | seconds |", "|---|---|"],
        *[f"| {name.removesuffix('_s')} | {seconds:.0f} |" for name, seconds in timings.items()],
        *["", "## Plots", "", *[f"![{plot.stem}]({plot.name})" for plot in plots], ""],
    ]
    atomic_write_text(folder / "report.md", "\n".join(lines))
    summary = {"report": str(folder / "report.md"), "timings": timings, "dataset": dataset}
    if comparison:
        summary["comparison"] = {"verdict": comparison["verdict"], "summary": comparison["summary"]}
    if diagnostics:
        summary["diagnostics"] = {
            "pairs": diagnostics["pairs"],
            "data_agrees": diagnostics["reward_replay"]["data"]["agrees"],
        }
    atomic_write_json(folder / "summary.json", {**summary, "provenance": provenance(configs["pipeline"])})
    return json.loads(json.dumps(summary, default=str))


def _copy_plots(plots: list[Path], folder: Path) -> list[Path]:
    """Copies the plots into the report folder; returns them (their names are the report's links)."""
    for plot in plots:
        shutil.copy2(plot, folder / plot.name)
    return plots


def _dataset_section(dataset: dict[str, Any]) -> list[str]:
    return [
        "## Dataset",
        "",
        f"{dataset['segments']} segments, {dataset['transitions']:,} transitions, {dataset['windows']} windows of "
        f"{dataset['window']} rows (task `{dataset['task']}`, state {dataset['state_dim']}, action "
        f"{dataset['action_dim']}).",
        "",
    ]


def _world_model_section(run_eval: dict[str, Any]) -> list[str]:
    """The RMSE table of the world model: its training horizon (``data.forecast``), and the long one when it was
    evaluated."""
    short, long = run_eval["short"], run_eval.get("long") or {}
    lines = [
        "## World model",
        "",
        "| horizon | RMSE (mean over steps, z-scored) | predict-the-mean floor | windows |",
        "|---|---|---|---|",
        f"| {len(short['rmse'])} | {short['rmse_mean']:.3f} | {_mean(short['mean_floor']):.3f} | {short['windows']} |",
    ]
    if long:
        lines.append(
            f"| {len(long['rmse'])} | {long['rmse_mean']:.3f} | {_mean(long['mean_floor']):.3f} | {long['windows']} |"
        )
    return [*lines, ""]


def _sweep_section(sweep_result: dict[str, Any]) -> list[str]:
    """The sweep's tables (the behaviour policy's checkpoint beside every cell, the data's continuation on its
    complete starts) and verdict, as ``sweep.md`` has them."""
    return [
        "## MOPO-PPO λ sweep (simulator evaluation from held-out starts)",
        "",
        Path(sweep_result["report"]["table"]).read_text().rstrip(),
        "",
    ]


def _mean(values: list[float]) -> float:
    return sum(values) / len(values)
