"""PNG plots of world-model results: per-step RMSE with the mean floor, training curves, per-group RMSE, and
curves over seeds drawn as a mean with a ±1 std band (:func:`plot_bands`, the comparison figures).

Every function takes plain data (the dicts of :mod:`worldmodel.evaluation.evaluate`, the rows of ``metrics.jsonl``,
arrays) and writes one PNG atomically. Figures are built with matplotlib's object API (no pyplot, no GUI backend),
so plotting works on a machine without a display.
"""

from __future__ import annotations

import textwrap
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from worldmodel.base.io import atomic_write
from worldmodel.base.metrics import read_jsonl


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


Curve = tuple[np.ndarray, np.ndarray]
"""One seed's curve: x of shape (P,) (non-decreasing) and y of shape (P,)."""


@dataclass
class Panel:
    """One axis of :func:`plot_bands`: curves of several variants, each over seeds."""

    xlabel: str
    ylabel: str
    curves: dict[str, list[Curve]]
    """Variant name -> one (x, y) curve per seed."""
    title: str = ""
    log_y: bool = False
    lines: dict[str, tuple[float, str]] = field(default_factory=dict)
    """Variant name -> (y, label) of a dotted horizontal line in the variant's colour (e.g. a threshold)."""


def mean_band(curves: list[Curve], points: int = 200) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and std over seeds on a common x grid, shapes (P,): a single curve is returned as it is (std 0);
    several are interpolated onto ``points`` x values spanning the range every seed covers."""
    if len(curves) == 1:
        x, y = curves[0]
        return np.asarray(x, dtype=float), np.asarray(y, dtype=float), np.zeros(len(y))
    low = max(float(np.min(x)) for x, _ in curves)
    high = min(float(np.max(x)) for x, _ in curves)
    grid = np.linspace(low, high, points) if high > low else np.array([low])
    values = np.stack([np.interp(grid, np.asarray(x, dtype=float), np.asarray(y, dtype=float)) for x, y in curves])
    return grid, values.mean(axis=0), values.std(axis=0)


def plot_bands(panels: list[Panel], path: str | Path, title: str = "") -> Path:
    """Side-by-side panels; each variant is its mean over seeds with a ±1 std band (paper, Training Configuration),
    in the same colour on every panel."""
    names = list(dict.fromkeys(name for panel in panels for name in panel.curves))
    colours = {name: f"C{index % 10}" for index, name in enumerate(names)}
    figure = Figure(figsize=(6.5 * len(panels), 4.5))
    axes = np.atleast_1d(figure.subplots(1, len(panels)))
    for axis, panel in zip(axes, panels, strict=True):
        for name, curves in panel.curves.items():
            if not curves:
                continue
            x, mean, std = mean_band(curves)
            seeds = f" ({len(curves)} seeds)" if len(curves) > 1 else ""
            axis.plot(x, mean, color=colours[name], label=f"{name}{seeds}")
            if len(curves) > 1:
                axis.fill_between(x, mean - std, mean + std, color=colours[name], alpha=0.2, linewidth=0)
        for name, (value, label) in panel.lines.items():
            axis.axhline(value, color=colours.get(name, "k"), linestyle=":", linewidth=1.5, label=label)
        axis.set(xlabel=panel.xlabel, ylabel=panel.ylabel)
        if panel.title:
            axis.set_title(panel.title, fontsize=9)
        if panel.log_y:
            axis.set_yscale("log")
        axis.grid(alpha=0.3)
        axis.legend(fontsize=8)
    if title:
        figure.suptitle(textwrap.fill(title, width=int(13 * 6.5 * len(panels))), fontsize=10)
    return _save(figure, path)
