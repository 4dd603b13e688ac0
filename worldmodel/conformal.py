"""Conformal thresholds for adaptive truncation (paper, Robustness: "a coverage guarantee could be obtained by
replacing the anchor with a conformal quantile calibrated on held-out rollouts").

The score of a held-out rollout is its epistemic u at the anchor step k: the per-window u of the model's own
rollout (:func:`anchor_step_uncertainty`; :func:`worldmodel.uncertainty.uncertainty_per_sample` over the model's
:attr:`~worldmodel.model.WorldModel.uncertainty_dims`, the u truncation tests). For n scores exchangeable with a new
rollout's, the split-conformal threshold T is the r-th smallest score with r = ceil((n + 1)(1 - alpha))
(:func:`conformal_rank`), and then P(u_new <= T) >= 1 - alpha, and < 1 - alpha + 1 / (n + 1) for continuous u
(Vovk, Gammerman and Shafer 2005; Lei et al. 2018, Theorem 2.2).

What it states and what it does not:

- It is a statement about one held-out rollout of the model it was measured on: ``mopo calibrate`` measures it at the
  end of the full-horizon warm-up (the model the first main iteration starts from). The stop rule then tests, as with
  anchor@k, the batch mean of u at every step >= h_min against T while training keeps lowering u; it reads "stop once
  the batch's u reaches the level that 1 - alpha of held-out rollouts stayed under at step k", not a guarantee of any
  main-phase rollout.
- Windows of one segment overlap by ``history`` rows and are not independent, so the held-out windows are split by
  segment (:func:`held_out_split`): T comes from one half, and the coverage is measured on windows of other segments.
- ``mopo calibrate`` pools the runs' calibration halves (equal n per run: the same split of the same data) into one
  T (:func:`conformal_entry`); the exact guarantee is each run's own T for its own model (``per_run``); for the pooled
  T, a held-out rollout of a calibration run drawn at random is covered at >= 1 - alpha in the tests' simulations
  (runs with u on scales 10x apart included), which is not a theorem here.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch

from worldmodel.data import WindowData
from worldmodel.errors import ConfigError
from worldmodel.evaluate import chunked
from worldmodel.model import Prediction, WorldModel
from worldmodel.rollout import autoregressive_rollout
from worldmodel.uncertainty import uncertainty_per_sample


def minimum_scores(alpha: float) -> int:
    """The fewest scores n for which the rank ceil((n + 1)(1 - alpha)) is at most n: ceil((1 - alpha) / alpha)."""
    return math.ceil(round((1.0 - alpha) / alpha, 9))


def conformal_rank(n: int, alpha: float) -> int:
    """r = ceil((n + 1)(1 - alpha)): the order statistic of n scores that is the split-conformal threshold.

    Raises:
        ConfigError: If r > n, i.e. the scores are too few for ``alpha`` (one line: n, alpha, the n needed).
    """
    # The upper side, on purpose: with the new rollout's score the n + 1 scores are exchangeable, so the new one is
    # at or below the r-th smallest of the other n with probability r / (n + 1) (ties aside); r / (n + 1) >= 1 - alpha
    # needs r >= (n + 1)(1 - alpha), so the rank is rounded up, never down (down would cover less than promised).
    # Rounded to 9 decimals first: in floats (n + 1)(1 - alpha) lands a hair above an integer that the decimal alpha
    # makes exact (100 * (1 - 0.1) = 90.00000000000001), which would take one rank more than the bound needs.
    rank = math.ceil(round((n + 1) * (1.0 - alpha), 9))
    if rank > n:
        raise ConfigError(
            f"conformal threshold: {n} held-out rollouts are too few for alpha={alpha:g} (the ceil((n+1)(1-alpha))-th "
            f"smallest of n needs n >= {minimum_scores(alpha)}); raise alpha, or hold out more validation windows "
            "(data.val_fraction, data.stride)"
        )
    return rank


@dataclass(frozen=True)
class ConformalThreshold:
    """A split-conformal threshold and what it was computed from.

    Attributes:
        value: T, the ``rank``-th smallest of the n scores.
        alpha: Miscoverage: P(u_new <= T) >= 1 - alpha for an exchangeable new score.
        n: Scores (held-out rollouts) it was computed from.
        rank: ceil((n + 1)(1 - alpha)).
    """

    value: float
    alpha: float
    n: int
    rank: int

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def conformal_threshold(scores: np.ndarray, alpha: float) -> ConformalThreshold:
    """The split-conformal threshold of ``scores`` (n,) at miscoverage ``alpha`` (:func:`conformal_rank`).

    Raises:
        ConfigError: If the scores are too few for ``alpha`` or not all finite.
    """
    scores = np.asarray(scores, dtype=np.float64).reshape(-1)
    if not np.isfinite(scores).all():
        raise ConfigError(
            f"conformal threshold: {int((~np.isfinite(scores)).sum())} of {scores.size} held-out u are not finite; "
            "the model diverged, retrain it (e.g. a lower optim.lr)"
        )
    rank = conformal_rank(scores.size, alpha)
    value = float(np.partition(scores, rank - 1)[rank - 1])
    return ConformalThreshold(value, float(alpha), int(scores.size), rank)


def coverage(scores: np.ndarray, threshold: float) -> float:
    """Fraction of ``scores`` (n,) at or below ``threshold``: the empirical coverage of T."""
    scores = np.asarray(scores, dtype=np.float64).reshape(-1)
    return float(np.mean(scores <= threshold)) if scores.size else math.nan


def held_out_split(windows: WindowData, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Window ids (of ``windows``, a held-out split) of a calibration half and a check half, split by segment.

    The segments are permuted with ``seed`` and dealt alternately, so no segment has windows in both halves.

    Returns:
        (calibration ids, check ids), each sorted int64.

    Raises:
        ConfigError: If the windows come from fewer than 2 segments.
    """
    dataset = windows.dataset
    segment_of = np.searchsorted(dataset.segment_starts, windows.starts, side="right") - 1
    segments = np.unique(segment_of)
    if segments.size < 2:
        raise ConfigError(
            f"conformal threshold: the validation windows come from {segments.size} segment(s), and calibration and "
            "coverage need windows of at least 2; raise data.val_fraction"
        )
    order = np.random.default_rng(seed).permutation(segments)
    calibration = np.isin(segment_of, order[0::2])
    return np.flatnonzero(calibration).astype(np.int64), np.flatnonzero(~calibration).astype(np.int64)


@torch.no_grad()
def anchor_step_uncertainty(
    model: WorldModel, windows: WindowData, window_ids: np.ndarray, steps: list[int], batch_size: int
) -> dict[int, np.ndarray]:
    """Per-window disagreement u at each forecast step in ``steps`` of the model's own rollout (eval mode).

    The global torch RNG (MC-Dropout masks, random-head feedback) is forked, so measuring does not move it.

    Args:
        model: The world model.
        windows: Held-out windows with at least ``max(steps)`` forecast rows.
        window_ids: Which of them. Shape: (n,).
        steps: Forecast steps k (1-based).
        batch_size: Windows per rollout batch.

    Returns:
        Step k -> (n,) float64 u, in the order of ``window_ids``.
    """
    last = max(steps)
    if windows.forecast < last:
        raise ConfigError(f"conformal threshold: step {last} needs windows of >= {last} forecast rows")
    values: dict[int, list[torch.Tensor]] = {step: [] for step in steps}
    was_training = model.training
    model.eval()
    device = next(model.parameters()).device
    with torch.random.fork_rng(devices=[device] if device.type == "cuda" else []):
        for ids in chunked(np.asarray(window_ids, dtype=np.int64), batch_size):
            batch = windows.batch(ids)

            def on_step(step: int, prediction: Prediction, _: int) -> None:
                if step in values:
                    values[step].append(uncertainty_per_sample(prediction, "disagreement", model.uncertainty_dims))

            autoregressive_rollout(model, batch.states, batch.actions, windows.history, last, on_step=on_step)
    model.train(was_training)
    return {step: torch.cat(parts).double().cpu().numpy() for step, parts in values.items()}


HeldOut = tuple[dict[int, np.ndarray], dict[int, np.ndarray]]
"""One run's held-out anchor-step u: (calibration half, check half), each step k -> (n,)."""


def conformal_entry(runs: list[HeldOut], anchor_thresholds: dict[str, float], alpha: float) -> dict[str, Any]:
    """The ``conformal`` part of a thresholds entry (:mod:`worldmodel.thresholds`).

    Args:
        runs: Each calibration run's held-out u (:data:`HeldOut`), the same steps in every run.
        anchor_thresholds: The entry's anchor@k thresholds (``anchor@k`` -> T), whose coverage is reported beside.
        alpha: Miscoverage.

    Returns:
        ``alpha``; ``n`` and ``check_windows`` (pooled over the runs); per ``anchor@k`` the pooled ``thresholds``, their
        ``coverage`` on the check windows and the ``anchor_coverage`` of the anchor@k thresholds there; ``per_run``:
        each run's own threshold, n and coverage.

    Raises:
        ConfigError: If a run's calibration half is too few for ``alpha``.
    """
    steps = sorted(runs[0][0])
    keys = {step: f"anchor@{step}" for step in steps}
    per_run = []
    for calibration, check in runs:
        own = {step: conformal_threshold(calibration[step], alpha) for step in steps}
        per_run.append(
            {
                "n": own[steps[0]].n,
                "thresholds": {keys[k]: own[k].value for k in steps},
                "coverage": {keys[k]: coverage(check[k], own[k].value) for k in steps},
            }
        )
    pooled = {step: np.concatenate([calibration[step] for calibration, _ in runs]) for step in steps}
    checked = {step: np.concatenate([check[step] for _, check in runs]) for step in steps}
    thresholds = {step: conformal_threshold(pooled[step], alpha) for step in steps}
    return {
        "alpha": float(alpha),
        "n": thresholds[steps[0]].n,
        "check_windows": int(checked[steps[0]].size),
        "thresholds": {keys[k]: thresholds[k].value for k in steps},
        "coverage": {keys[k]: coverage(checked[k], thresholds[k].value) for k in steps},
        "anchor_coverage": {keys[k]: coverage(checked[k], anchor_thresholds[keys[k]]) for k in steps},
        "per_run": per_run,
    }
