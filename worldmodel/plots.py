"""PNG plots of world-model results: per-step RMSE with the mean floor, training curves, per-group RMSE.

Every function takes plain data (the dicts of :mod:`worldmodel.evaluate`, the rows of ``metrics.jsonl``)
and writes one PNG atomically. Figures are built with matplotlib's object API (no pyplot, no GUI backend),
so plotting works on a machine without a display.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from worldmodel.io import atomic_write
from worldmodel.metrics import read_jsonl


def _save(figure: Figure, path: str | Path) -> Path:
    figure.tight_layout()
    return atomic_write(path, lambda tmp: figure.savefig(tmp, format="png", dpi=120))


def plot_step_rmse(results: dict[str, dict[str, Any]], path: str | Path, title: str) -> Path:
    """RMSE per forecast step for several runs, with the predict-the-mean floor drawn beside them.

    Args:
        results: Run name -> :meth:`RolloutErrors.to_dict` output.
        path: PNG to write.
        title: Plot title.
    """
    figure = Figure(figsize=(6.5, 4))
    axis = figure.subplots()
    floor = None
    for name, result in results.items():
        steps = np.arange(1, len(result["rmse"]) + 1)
        axis.plot(steps, result["rmse"], label=name)
        floor = result["mean_floor"]
    if floor is not None:
        axis.plot(np.arange(1, len(floor) + 1), floor, "k--", linewidth=1, label="predict-the-mean floor")
    axis.set_xlabel("forecast step")
    axis.set_ylabel("RMSE (z-scored units)")
    axis.set_title(title)
    axis.grid(alpha=0.3)
    axis.legend(fontsize=8)
    return _save(figure, path)


def plot_group_rmse(results: dict[str, dict[str, Any]], path: str | Path, step: int | None = None) -> Path:
    """RMSE per named state group at one forecast step (default: the last), one bar per run and group."""
    names = list(results)
    groups = list(next(iter(results.values()))["group_rmse"])
    figure = Figure(figsize=(max(6.0, 0.45 * len(groups) * max(1, len(names))), 4))
    axis = figure.subplots()
    width = 0.8 / max(1, len(names))
    for index, name in enumerate(names):
        values = [results[name]["group_rmse"][g][(step or len(results[name]["rmse"])) - 1] for g in groups]
        axis.bar(np.arange(len(groups)) + index * width, values, width, label=name)
    axis.set_xticks(np.arange(len(groups)) + 0.4 - width / 2, groups, rotation=30, ha="right")
    axis.set_ylabel("RMSE (z-scored units)")
    axis.set_title(f"RMSE per observation group at step {step or 'last'}")
    axis.legend(fontsize=8)
    return _save(figure, path)


def plot_training_curves(runs: dict[str, Path], path: str | Path) -> Path:
    """Validation RMSE against cumulative rollout steps, and rollout length and uncertainty over iterations.

    Args:
        runs: Run name -> run folder holding ``metrics.jsonl``.
        path: PNG to write.
    """
    figure = Figure(figsize=(14, 4))
    axes = figure.subplots(1, 3)
    for name, folder in runs.items():
        rows = read_jsonl(Path(folder) / "metrics.jsonl")
        val = [r for r in rows if r.get("world_model/val_rmse_mean") is not None]
        axes[0].plot(
            [r["world_model/cumulative_rollout_steps"] for r in val],
            [r["world_model/val_rmse_mean"] for r in val],
            label=name,
        )
        axes[1].plot([r["step"] for r in rows], [r["world_model/rollout_length"] for r in rows], label=name)
        axes[2].plot(
            [r["step"] for r in val], [r.get("world_model/val_epistemic_mean", np.nan) for r in val], label=name
        )
    axes[0].set(xlabel="cumulative rollout steps", ylabel="validation RMSE, mean over 32 steps")
    axes[1].set(xlabel="iteration", ylabel="executed rollout length")
    axes[2].set(xlabel="iteration", ylabel="validation epistemic uncertainty", yscale="log")
    for axis in axes:
        axis.grid(alpha=0.3)
        axis.legend(fontsize=8)
    return _save(figure, path)
