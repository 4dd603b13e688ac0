"""How imagined training episodes end, over PPO iterations: the figure that shows an exit trap or its absence.

A policy that learns to end its imagined episodes early (through the range guard, a task termination or the
learned termination head) shows it here first: the mean episode length falls and one end cause takes over. Both
come from the per-iteration ``imagination/*`` rows of a MOPO-PPO run's ``metrics.jsonl``
(:class:`mopo.policy.train.RolloutStatsVecEnv`), against the imagined env-steps trained on so far.

- :func:`episode_curves`: per group (e.g. λ), the episode length and each end cause's share of the ended
  episodes, (S, T) over the seeds, on the iterations every seed has;
- :func:`plot_episode_curves`: the two panels, mean over seeds with a min-max band;
- :func:`sweep_episode_figure`: the figure of a λ sweep's cells (``episodes_over_iterations.png``).
"""

from __future__ import annotations

import json
from collections.abc import Hashable, Iterable
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from mopo.imagination.episodes import END_CAUSES
from worldmodel.base.io import atomic_write
from worldmodel.base.metrics import read_jsonl

LENGTH_KEY = "imagination/episode_length"


def episode_curves(
    runs: Iterable[tuple[Hashable, Path]], steps_per_iteration: dict[Hashable, int]
) -> dict[Hashable, dict[str, np.ndarray]]:
    """Per group: ``env_steps`` (T,), ``episode_length`` (S, T) and ``share/<cause>`` (S, T) for each cause of
    :data:`END_CAUSES` (its count over the iteration's ended episodes), from each run folder's ``metrics.jsonl``.

    Args:
        runs: (group, run folder) pairs; the seeds of one group share its key.
        steps_per_iteration: Imagined env-steps per PPO iteration of each group (N x steps per env).
    """
    grouped: dict[Hashable, list[dict[int, dict]]] = {}
    for group, folder in runs:
        path = Path(folder) / "metrics.jsonl"
        rows = {row["step"]: row for row in read_jsonl(path) if LENGTH_KEY in row} if path.exists() else {}
        if rows:
            grouped.setdefault(group, []).append(rows)
    curves = {}
    for group, seeds in grouped.items():
        steps = sorted(set.intersection(*(set(rows) for rows in seeds)))

        def values(key: str, seeds: list[dict[int, dict]] = seeds, steps: list[int] = steps) -> np.ndarray:
            return np.array([[rows[step].get(key, np.nan) for step in steps] for rows in seeds], dtype=float)

        counts = {cause: values(f"imagination/{cause}") for cause in END_CAUSES}
        total = np.sum([np.nan_to_num(count) for count in counts.values()], axis=0)
        curve = {
            "env_steps": np.array(steps) * steps_per_iteration[group],
            "episode_length": values(LENGTH_KEY),
        }
        with np.errstate(invalid="ignore", divide="ignore"):
            curve.update(
                {f"share/{cause}": np.where(total > 0, count / total, np.nan) for cause, count in counts.items()}
            )
        curves[group] = curve
    return curves


def plot_episode_curves(curves: dict[Hashable, dict[str, np.ndarray]], path: Path, label: str = "λ") -> Path:
    """Mean episode length (left) and the range guard's share of the ended episodes (right) over imagined
    env-steps, one colour per group, mean over seeds with a min-max band; written atomically as PNG."""
    figure = Figure(figsize=(10, 4))
    length_axis, share_axis = figure.subplots(1, 2)
    for index, (group, curve) in enumerate(curves.items()):
        colour, x = f"C{index % 10}", curve["env_steps"]
        guard = np.nan_to_num(curve["share/out_of_range_terminations"]) + np.nan_to_num(
            curve["share/nonfinite_terminations"]
        )
        for axis, value in ((length_axis, curve["episode_length"]), (share_axis, guard)):
            axis.plot(x, np.nanmean(value, axis=0), color=colour, label=f"{label}={group}")
            axis.fill_between(x, np.nanmin(value, axis=0), np.nanmax(value, axis=0), color=colour, alpha=0.15)
    length_axis.set(xlabel="imagined env-steps", ylabel="mean length of the ended episodes [steps]")
    share_axis.set(xlabel="imagined env-steps", ylabel="share ended by the range guard", ylim=(-0.02, 1.02))
    for axis in (length_axis, share_axis):
        axis.grid(alpha=0.3)
        axis.legend(fontsize=7)
    figure.tight_layout()
    return atomic_write(path, lambda tmp: figure.savefig(tmp, format="png", dpi=110))


def sweep_episode_figure(cells: list[dict[str, Any]], path: Path) -> Path | None:
    """The figure of a λ sweep's cells (records of :func:`mopo.experiments.sweep.run_cell`), one group per λ (and κ),
    the imagined env-steps per iteration read from each run's ``run.json``; None when no run logged episodes."""
    runs, per_iteration = [], {}
    for cell in cells:
        folder = Path(cell["run_dir"])
        kappa = cell.get("truncate_kappa")
        group = f"{cell['penalty_lambda']:g}" + (f", κ={kappa:g}" if kappa is not None else "")
        config = json.loads((folder / "run.json").read_text())["config"]
        per_iteration[group] = config["imagination"]["num_envs"] * config["num_steps_per_env"]
        runs.append((group, folder))
    curves = episode_curves(runs, per_iteration)
    return plot_episode_curves(curves, path) if curves else None
