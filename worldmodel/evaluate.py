"""World-model evaluation on validation data, in normalized (z-scored) units (paper, Sec. Evaluation Metrics).

- RMSE per forecast step over the training horizon (``data.forecast`` steps, 32 in the shipped configs) on
  validation windows;
- long-horizon open-loop RMSE up to 160 steps (the MOPO imagination depth) on held-out segments long
  enough for 32 history + 160 forecast rows;
- the predict-the-mean floor on the same targets (predicting the training mean is 0 in normalized
  units, so the floor is the targets' RMS: about 1.0, less for dimensions held constant);
- RMSE per observation group (the task's named slices);
- epistemic and aleatoric uncertainty per step.

All metrics come from :func:`rollout_errors`; training validation (:class:`~worldmodel.trainer.Trainer`)
uses the same function, so the numbers in the training log and in ``mopo eval-wm`` are one measure.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from worldmodel.checkpoint import LoadedWorldModel, check_checkpoint_fits, load_checkpoint, load_world_model
from worldmodel.config import from_dict, to_dict
from worldmodel.data import Batch, DataConfig, load_splits
from worldmodel.dataset import TrajectoryDataset
from worldmodel.errors import ConfigError
from worldmodel.io import atomic_write_json, provenance, resolve_device
from worldmodel.model import WorldModel
from worldmodel.ranges import bounded, check_ranges
from worldmodel.rollout import autoregressive_rollout
from worldmodel.uncertainty import aleatoric, epistemic_per_dim, mean_over_dims


@dataclass
class RolloutErrors:
    """Open-loop errors per forecast step, aggregated over many windows.

    Attributes:
        rmse: RMSE over all state dims, shape (H,).
        group_rmse: RMSE per named state slice, each of shape (H,).
        group_epistemic: Mean epistemic uncertainty per named state slice (the members' variance averaged over
            the slice's dims instead of all D; its informative ones where the model's u is over those), each of
            shape (H,): which part of the state the members disagree on.
        mean_floor: RMSE of predicting the training mean, shape (H,).
        epistemic: Mean epistemic uncertainty, shape (H,).
        aleatoric: Mean aleatoric (predicted) variance, shape (H,).
        windows: How many windows were evaluated.
    """

    rmse: np.ndarray
    group_rmse: dict[str, np.ndarray]
    group_epistemic: dict[str, np.ndarray]
    mean_floor: np.ndarray
    epistemic: np.ndarray
    aleatoric: np.ndarray
    windows: int

    def to_dict(self) -> dict[str, Any]:
        return {
            "rmse": self.rmse.tolist(),
            "rmse_mean": float(self.rmse.mean()),
            "group_rmse": {name: values.tolist() for name, values in self.group_rmse.items()},
            "group_epistemic": {name: values.tolist() for name, values in self.group_epistemic.items()},
            "mean_floor": self.mean_floor.tolist(),
            "epistemic": self.epistemic.tolist(),
            "aleatoric": self.aleatoric.tolist(),
            "windows": self.windows,
        }


def point_prediction(model: WorldModel, prediction) -> torch.Tensor:
    """The model's point prediction of the next state, shape (B, D): what it feeds back, averaged over
    members where each member feeds back its own (independent backbones)."""
    state = model.feedback_state(prediction)
    return state.mean(dim=0) if state.dim() == 3 else state


@torch.no_grad()
def rollout_errors(
    model: WorldModel, batches: Iterable[Batch], history: int, horizon: int, layout: dict[str, tuple[int, int]]
) -> RolloutErrors:
    """Rolls the model open-loop over every batch for ``horizon`` steps and aggregates errors per step.

    Args:
        model: The world model (set to eval mode here; MC-Dropout keeps its dropout active by design).
        batches: Batches of windows with at least ``history + horizon`` rows.
        history: Teacher-forced history length.
        horizon: Forecast steps.
        layout: Named state slices, name -> (start, stop).
    """
    was_training = model.training
    model.eval()
    device = next(model.parameters()).device
    sums = {
        "squared": torch.zeros(horizon, device=device),
        "floor": torch.zeros(horizon, device=device),
        "epistemic": torch.zeros(horizon, device=device),
        "aleatoric": torch.zeros(horizon, device=device),
    }
    groups = {name: torch.zeros(horizon, device=device) for name in layout}
    dims = model.uncertainty_dims
    group_disagreement = {name: torch.zeros(horizon, device=device) for name in layout}
    total = 0
    for batch in batches:

        def on_step(step: int, prediction, target_row: int, batch: Batch = batch) -> None:
            target = batch.states[:, target_row]
            squared = (point_prediction(model, prediction) - target).square()
            sums["squared"][step - 1] += squared.mean(dim=-1).sum()
            sums["floor"][step - 1] += target.square().mean(dim=-1).sum()
            disagreement = epistemic_per_dim(prediction)
            sums["epistemic"][step - 1] += mean_over_dims(disagreement, dims).sum()
            sums["aleatoric"][step - 1] += aleatoric(prediction).sum()
            for name, (start, stop) in layout.items():
                groups[name][step - 1] += squared[:, start:stop].mean(dim=-1).sum()
                in_group = None if dims is None else dims[start:stop]
                group_disagreement[name][step - 1] += mean_over_dims(disagreement[:, start:stop], in_group).sum()

        autoregressive_rollout(model, batch.states, batch.actions, history, horizon, on_step=on_step)
        total += batch.states.shape[0]
    model.train(was_training)
    if total == 0:
        raise ValueError("no windows to evaluate: the validation split has no window long enough for this horizon")

    def per_step(values: torch.Tensor, root: bool) -> np.ndarray:
        mean = (values / total).cpu().numpy()
        return np.sqrt(mean) if root else mean

    return RolloutErrors(
        rmse=per_step(sums["squared"], True),
        group_rmse={name: per_step(values, True) for name, values in groups.items()},
        group_epistemic={name: per_step(values, False) for name, values in group_disagreement.items()},
        mean_floor=per_step(sums["floor"], True),
        epistemic=per_step(sums["epistemic"], False),
        aleatoric=per_step(sums["aleatoric"], False),
        windows=total,
    )


def chunked(window_ids: np.ndarray, chunk: int) -> Iterable[np.ndarray]:
    """Splits window ids into consecutive chunks of at most ``chunk``."""
    for begin in range(0, len(window_ids), chunk):
        yield window_ids[begin : begin + chunk]


def subset(count: int, limit: int, seed: int) -> np.ndarray:
    """A fixed, sorted subset of ``limit`` ids out of ``count`` (all of them when ``limit`` is 0 or large)."""
    if limit == 0 or limit >= count:
        return np.arange(count)
    return np.sort(np.random.default_rng(seed).choice(count, size=limit, replace=False))


@dataclass
class EvalConfig:
    """``mopo eval-wm runs=[runs/a,runs/b] out=runs/eval``: evaluate world models and plot them together."""

    runs: list[str] = field(default_factory=list)
    """Run folders (or checkpoint files) of trained world models."""
    out: str = "runs/eval_wm"
    """Output folder for ``eval.json`` and the PNG plots."""
    long_horizon: int = bounded(160, low=0)
    """Open-loop forecast steps for the long-horizon RMSE (0 skips it)."""
    max_windows: int = bounded(2048, low=0)
    """Validation windows evaluated per horizon (0 = all)."""
    batch_size: int = bounded(512, low=1)
    """Windows per evaluation batch."""
    data_path: str = ""
    """Dataset folder; empty = the one each model was trained on."""
    device: str = "auto"
    """``auto``, ``cpu`` or ``cuda``."""
    seed: int = bounded(0, low=0)
    """Seed of the window subset."""

    def __post_init__(self) -> None:
        check_ranges(self)
        if not self.runs:
            raise ConfigError("eval-wm: runs is empty; pass runs=[runs/wm_a,runs/wm_b]")


def evaluate_run(loaded: LoadedWorldModel, config: EvalConfig, device: torch.device) -> dict[str, Any]:
    """Evaluates one trained model at its training horizon and at ``config.long_horizon``."""
    data_config = from_dict(DataConfig, loaded.config["data"], f"{loaded.path}: data")
    if config.data_path:
        data_config = from_dict(DataConfig, {**loaded.config["data"], "path": config.data_path}, "eval-wm data")
    meta = TrajectoryDataset.open(data_config.path, verify=False).meta
    check_checkpoint_fits(load_checkpoint(loaded.path), meta, f"eval-wm: {loaded.path} on dataset {data_config.path}")
    _, _, _, val = load_splits(data_config, device, normalizer=loaded.normalizer)
    history, forecast = data_config.history, data_config.forecast
    layout = loaded.meta.layout
    ids = subset(val.num_windows, config.max_windows, config.seed)
    result: dict[str, Any] = {
        "run": str(loaded.path),
        "short": rollout_errors(
            loaded.model, (val.batch(chunk) for chunk in chunked(ids, config.batch_size)), history, forecast, layout
        ).to_dict(),
    }
    if config.long_horizon:
        starts = val.long_horizon_starts(history, config.long_horizon)
        if len(starts) == 0:
            result["long"] = None
            result["long_note"] = (
                f"no validation segment has {history + config.long_horizon} rows; long-horizon RMSE skipped"
            )
        else:
            picks = starts[subset(len(starts), config.max_windows, config.seed)]
            batches = (val.rows(chunk, history + config.long_horizon) for chunk in chunked(picks, config.batch_size))
            result["long"] = rollout_errors(loaded.model, batches, history, config.long_horizon, layout).to_dict()
    return result


def evaluate_runs(config: EvalConfig) -> dict[str, Any]:
    """Evaluates every run, writes ``eval.json`` and the comparison plots into ``config.out``."""
    from worldmodel.plots import plot_group_rmse, plot_step_rmse, plot_training_curves

    device = resolve_device(config.device)
    out = Path(config.out)
    results = {}
    for run in config.runs:
        loaded = load_world_model(run, device)
        results[_run_name(run)] = evaluate_run(loaded, config, device)
    report = {"results": results, "provenance": provenance(to_dict(config), config.seed)}
    atomic_write_json(out / "eval.json", report)
    horizons = sorted({len(r["short"]["rmse"]) for r in results.values()})  # each model's data.forecast
    title = f"validation, {'/'.join(str(h) for h in horizons)} steps"
    plot_step_rmse({name: r["short"] for name, r in results.items()}, out / "rmse_per_step.png", title)
    long = {name: r["long"] for name, r in results.items() if r.get("long")}
    if long:
        plot_step_rmse(long, out / "rmse_long_horizon.png", f"open loop, {config.long_horizon} steps")
    plot_group_rmse({name: r["short"] for name, r in results.items()}, out / "rmse_per_group.png")
    plot_training_curves({_run_name(run): _run_folder(run) for run in config.runs}, out / "training_curves.png")
    return report


def _run_name(run: str) -> str:
    path = Path(run)
    return path.parent.name if path.suffix == ".pt" else path.name


def _run_folder(run: str) -> Path:
    path = Path(run)
    return path.parent if path.suffix == ".pt" else path
