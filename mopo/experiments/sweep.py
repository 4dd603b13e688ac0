"""λ × seed sweeps of MOPO-PPO (paper, Appendix C): train and evaluate every cell, resumable.

``mopo sweep --config configs/ant/mopo.yaml lambdas=[0,0.5,1,2,5] seeds=3`` trains one policy per
(λ, seed) cell in the world model, evaluates it in the simulator from held-out starts, and writes
``cells/lambda_<λ>_seed_<s>/cell.json``. A cell whose ``cell.json`` exists is finished and skipped on a
rerun; an interrupted cell resumes from its policy checkpoint. When all cells are done, the behaviour policy's
checkpoint is evaluated by every cell's own final-evaluation config into ``behaviour/lambda_<λ>_seed_<s>.json``
(read back on a rerun) and set beside the cell with the data's own continuation (:mod:`mopo.diagnostics.yardstick`);
then the report (:mod:`mopo.reports.report`) writes ``sweep.csv``, ``sweep.md`` and the PNG plots into the sweep folder.

The sweep's own keys (``lambdas``, ``seeds``, ``sweep_dir``, ``final_eval_starts``, ``behaviour_policy``) sit
beside the MOPO-PPO run's keys in one config; everything else configures each cell's ``train-policy`` run.
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Callable, Iterator
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from mopo.diagnostics.yardstick import behaviour_checkpoint, cell_yardstick, evaluate_behaviour
from mopo.evaluation.sim_evaluator import SimEvalConfig
from mopo.experiments.cells import CellJob, CellsConfig, run_cells
from mopo.policy.evaluate import EvaluateConfig, evaluate_policy
from mopo.policy.mopo_config import MopoConfig
from mopo.policy.train import train_policy
from mopo.reports.report import write_sweep_report
from worldmodel.base.config import ConfigFiles, config_data, from_dict, replace, to_dict
from worldmodel.base.errors import ConfigError
from worldmodel.base.io import atomic_write_json, provenance
from worldmodel.base.lock import FolderLock
from worldmodel.base.ranges import bounded
from worldmodel.data.dataset import TrajectoryDataset


@dataclass
class SweepConfig(CellsConfig):
    """The grid of a λ sweep and where its cells run (:class:`~mopo.experiments.cells.CellsConfig`); the remaining keys
    of the same config file configure each cell's run."""

    lambdas: list[float] = bounded([0.0, 0.5, 1.0, 2.0, 5.0], low=0, nonempty=True)
    """Uncertainty penalties λ (reward r − λ·u)."""
    seeds: int = bounded(3, low=1)
    """Seeds per λ (0 .. seeds-1)."""
    sweep_dir: str = "runs/sweep/ant"
    """Output folder: cells/, sweep.csv, sweep.md, plots."""
    final_eval_starts: int = bounded(64, low=1)
    """Held-out start states of each cell's final simulator evaluation."""
    behaviour_policy: str = ""
    """The behaviour policy's rsl-rl checkpoint every cell is set against (:mod:`mopo.diagnostics.yardstick`), e.g. an
    earlier ``ppo/model_<iteration>.pt`` of the collection; empty takes the collection's ``ppo_final.pt`` beside the
    dataset folder, and a dataset without one (an imported dataset) is reported as having no yardstick."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if len({cell_name(value, 0) for value in self.lambdas}) != len(self.lambdas):
            raise ConfigError(f"sweep: lambdas {self.lambdas} repeat a value (cells are named by λ to 6 digits)")


SWEEP_KEYS = {f.name for f in fields(SweepConfig)}


def load_sweep_config(files: ConfigFiles = None, overrides: list[str] | None = None) -> tuple[SweepConfig, MopoConfig]:
    """Splits one config (files + overrides, layered as in :func:`~worldmodel.base.config.load_config`, with
    ``MopoConfig``'s aliases) into the sweep grid and the per-cell MOPO-PPO config.

    Raises:
        ConfigError: On unknown keys or bad values in either part.
    """
    data, where = config_data(SweepConfig, files, overrides, aliases=MopoConfig.ALIASES)
    sweep = from_dict(SweepConfig, {k: v for k, v in data.items() if k in SWEEP_KEYS}, where)
    return sweep, from_dict(MopoConfig, {k: v for k, v in data.items() if k not in SWEEP_KEYS}, where)


def cell_name(penalty_lambda: float, seed: int) -> str:
    """Folder name of one cell, e.g. ``lambda_0.5_seed_1``."""
    return f"lambda_{penalty_lambda:g}_seed_{seed}"


def cell_config(base: MopoConfig, sweep: SweepConfig, penalty_lambda: float, seed: int) -> MopoConfig:
    """The ``train-policy`` config of one cell: the base with λ, seed and run folder set."""
    run_dir = str(Path(sweep.sweep_dir) / "cells" / cell_name(penalty_lambda, seed))
    return replace(base, imagination={"penalty_lambda": float(penalty_lambda)}, seed=seed, run_dir=run_dir)


def final_evaluation_config(
    config: MopoConfig, sweep: SweepConfig, seed: int, policy: str | Path, out: str | Path
) -> EvaluateConfig:
    """The ``mopo evaluate`` config of a cell's final evaluation (its world model and imagination, λ included,
    ``final_eval_starts`` held-out starts, ``sim_eval_horizon`` steps, the cell's seed) for ``policy``: the cell's
    run folder, or a yardstick evaluated exactly like it (the behaviour policy, :mod:`mopo.diagnostics.yardstick`)."""
    return EvaluateConfig(
        policy=str(policy),
        world_model=config.world_model,
        data_path=config.data_path,
        imagination=config.imagination,
        eval=SimEvalConfig(sweep.final_eval_starts, config.sim_eval_horizon, "val", seed),
        seed=seed,
        device=config.device,
        out=str(out),
    )


ProgressCallback = Callable[[dict[str, Any]], None]


def run_cell(
    base: MopoConfig,
    sweep: SweepConfig,
    penalty_lambda: float,
    seed: int,
    progress: ProgressCallback | None = None,
) -> dict[str, Any]:
    """Trains and evaluates one cell unless its ``cell.json`` exists; returns the cell's record."""
    config = cell_config(base, sweep, penalty_lambda, seed)
    run_dir = Path(config.run_dir)
    done = run_dir / "cell.json"
    if done.exists():
        return json.loads(done.read_text())
    summary = train_policy(config, progress=progress)
    final = final_evaluation_config(config, sweep, seed, run_dir, run_dir / "final_evaluation.json")
    evaluation = evaluate_policy(final)
    record = {
        "penalty_lambda": float(penalty_lambda),
        "seed": seed,
        "run_dir": str(run_dir),
        "uncertainty": config.imagination.uncertainty,
        "penalty_mode": config.imagination.penalty,
        "u_ref": evaluation["setup"]["penalty"]["u_ref"],
        "u_ref_source": evaluation["setup"]["penalty"]["u_ref_source"],
        "reward_scale": evaluation["setup"]["penalty"]["reward_scale"],
        "iterations": summary["iterations"],
        "imagined_return": evaluation["imagined"]["return_mean"],
        "imagined_penalized_return": evaluation["imagined"]["penalized_return_mean"],
        "simulated_return": evaluation["simulated"]["return_mean"],
        "gap": evaluation["gap"]["return"],
        "gap_penalized": evaluation["gap"]["penalized_return"],
        "uncertainty_mean": evaluation["imagined"]["uncertainty_mean"],
        "imagined_episode_length": evaluation["imagined"]["episode_length_mean"],
        "simulated_episode_length": evaluation["simulated"]["episode_length_mean"],
        "state_rmse_mean": evaluation["state_rmse"]["mean"],
        "behaviour": evaluation.get("behaviour"),
        "truncate_kappa": config.imagination.truncate_kappa,
        "selection": summary.get("selection"),
    }
    atomic_write_json(done, record)
    return record


def with_yardsticks(
    cells: list[dict[str, Any]], base: MopoConfig, sweep: SweepConfig, progress: ProgressCallback | None = None
) -> list[dict[str, Any]]:
    """The cells' records, each with its ``yardstick`` (:func:`mopo.diagnostics.yardstick.cell_yardstick`): the
    behaviour checkpoint evaluated by the cell's own final-evaluation config into ``<sweep_dir>/behaviour/<cell>.json``
    (a report made by the same config is read back), and the data's continuation on the cell's starts.

    Raises:
        ConfigError: If ``sweep.behaviour_policy`` names a file that does not exist or cannot be evaluated here.
    """
    folder = Path(sweep.sweep_dir) / "behaviour"
    datasets: dict[str, TrajectoryDataset] = {}
    measured = []
    for index, cell in enumerate(cells):
        value, seed = cell["penalty_lambda"], cell["seed"]
        offline = json.loads((Path(cell["run_dir"]) / "final_evaluation.json").read_text())
        path = offline["setup"]["dataset"]
        checkpoint, missing = behaviour_checkpoint(sweep.behaviour_policy, path)
        behaviour = None
        if checkpoint is not None:
            if progress is not None:
                progress({"lambda": value, "seed": seed, "cell": index, "cells": len(cells), "phase": "behaviour"})
            out = folder / f"{cell_name(value, seed)}.json"
            config = final_evaluation_config(cell_config(base, sweep, value, seed), sweep, seed, checkpoint, out)
            behaviour = evaluate_behaviour(config)
        if path not in datasets:
            datasets[path] = TrajectoryDataset.open(path, verify=False)
        measured.append({**cell, "yardstick": cell_yardstick(offline, behaviour, missing, datasets[path])})
    return measured


def run_sweep(sweep: SweepConfig, base: MopoConfig, progress: ProgressCallback | None = None) -> dict[str, Any]:
    """Runs every (λ, seed) cell (finished ones are read back) on the sweep's backend, sets each beside its
    yardstick (:func:`with_yardsticks`), then writes the report; the returned cells hold their ``yardstick``.

    The sweep folder is locked for the whole sweep (:func:`sweep_folder`); each cell's ``train-policy`` run locks
    its own cell folder.

    Raises:
        ConfigError: If ``world_model`` is empty.
        FolderLockedError: If another process writes into ``sweep_dir``.
    """
    with sweep_folder(sweep, base) as folder:
        return sweep_result(folder, run_cells(sweep_jobs(sweep, base), sweep, progress), base, sweep, progress)


@contextlib.contextmanager
def sweep_folder(sweep: SweepConfig, base: MopoConfig) -> Iterator[Path]:
    """Holds ``sweep_dir`` (:class:`~worldmodel.base.lock.FolderLock`) with the sweep's record ``sweep.json`` written,
    while its cells run; yields the folder.

    Raises:
        ConfigError: If ``world_model`` is empty.
        FolderLockedError: If another process writes into ``sweep_dir``.
    """
    if not base.world_model:
        raise ConfigError("sweep: world_model is empty; pass world_model=<mopo train-wm run or checkpoint.pt>")
    folder = Path(sweep.sweep_dir)
    with FolderLock(folder, "sweep"):
        atomic_write_json(folder / "sweep.json", {"sweep": to_dict(sweep), "cell": to_dict(base), **provenance({})})
        yield folder


def sweep_jobs(sweep: SweepConfig, base: MopoConfig) -> list[CellJob]:
    """The cell engine's jobs of every (λ, seed) cell, λ-major, each named by its folder (:func:`cell_name`)."""
    return [
        CellJob(
            cell_name(penalty_lambda, seed),
            {"lambda": penalty_lambda, "seed": seed},
            run_cell,
            (base, sweep, penalty_lambda, seed),
        )
        for penalty_lambda in sweep.lambdas
        for seed in range(sweep.seeds)
    ]


def sweep_result(
    folder: Path,
    cells: list[dict[str, Any]],
    base: MopoConfig,
    sweep: SweepConfig,
    progress: ProgressCallback | None = None,
) -> dict[str, Any]:
    """Sets the finished cells' records (in the order of :func:`sweep_jobs`, from any backend) beside their
    yardsticks (:func:`with_yardsticks`, in this process, after the cells) and writes the report into ``folder``;
    returns :func:`run_sweep`'s result.

    Raises:
        ConfigError: If ``sweep.behaviour_policy`` names a file that does not exist or cannot be evaluated here.
    """
    cells = with_yardsticks(cells, base, sweep, progress)
    return {"sweep_dir": str(folder), "cells": cells, "report": write_sweep_report(folder, cells)}
