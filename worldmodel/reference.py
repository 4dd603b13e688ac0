"""The reference uncertainty u_ref of a trained world model: the scale that makes the MOPO penalty dimensionless.

The imagination's penalty is ``lambda * u / u_ref`` (``mopo/penalty.py``), so ``lambda = 1`` costs one reward unit
per step at the uncertainty the world model was calibrated at. u_ref is computed here and nowhere else, from
the same estimator and the same rollout as the imagination's u (paper, Sec. "Adaptive Rollout Truncation"):

1. ``disagreement`` of a model trained ``truncation.mode=adaptive``: the threshold T its truncation tested (the
   checkpoint's ``threshold``; anchor@k or the conformal threshold of a calibration when it came from a thresholds
   file);
2. ``disagreement`` otherwise: the validation u at forecast step ``step`` (default 2, the paper's anchor) of the
   run's last validation row in ``metrics.jsonl`` beside the checkpoint;
3. where neither exists (a model that was not trained by ``mopo train-wm``) and for ``max_std``, which training
   never records: the batch-mean u at forecast step ``step`` measured here on the given windows, with
   :func:`~worldmodel.rollout.autoregressive_rollout` (the trainer's and the validation's rollout). A measurement
   of 0 or a non-finite one (members that never disagree, e.g. a test model with zeroed heads, or that overflow)
   gives u_ref = 1 with source ``degenerate_measurement``: the penalty is then the raw one, and says so.

All three are batch means over windows of the per-sample u at one forecast step, in the estimator's units
(:data:`worldmodel.uncertainty.UNITS`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from worldmodel.checkpoint import LoadedWorldModel, load_world_model
from worldmodel.data import WindowData
from worldmodel.errors import ConfigError
from worldmodel.metrics import read_jsonl
from worldmodel.model import Prediction, WorldModel
from worldmodel.rollout import autoregressive_rollout
from worldmodel.thresholds import ResolvedThreshold
from worldmodel.uncertainty import UNITS, Estimator, batch_uncertainty, uncertainty_per_sample

MEASURE_WINDOWS = 256
"""Windows the measured u_ref (case 3) averages over: evenly spaced over the split, so it is deterministic."""


@dataclass(frozen=True)
class ReferenceUncertainty:
    """u_ref and where it came from.

    Attributes:
        value: u_ref (> 0), in the estimator's units.
        source: ``calibrated_threshold``, ``validation_metrics``, ``measured`` or ``degenerate_measurement``.
        detail: One line naming the file, key or windows it was read from.
        estimator: ``disagreement`` or ``max_std``.
        forecast_step: Forecast step of the value (the anchor k of a calibrated threshold; None when T was set by
            hand in the training config).
        units: The estimator's quantity and units.
    """

    value: float
    source: str
    detail: str
    estimator: Estimator
    forecast_step: int | None
    units: str

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def reference_uncertainty(
    world_model: LoadedWorldModel | str | Path,
    estimator: Estimator = "disagreement",
    step: int = 2,
    windows: WindowData | None = None,
) -> ReferenceUncertainty:
    """u_ref of a world model (module docstring for the order of the sources).

    Args:
        world_model: A loaded world model, or its run folder / checkpoint file.
        estimator: The estimator of the u it scales.
        step: Forecast step of the validation or measured value (1-based; 2 = the paper's anchor).
        windows: Windows to measure on (``history + forecast`` rows, ``forecast >= step``) when nothing is recorded.

    Raises:
        ConfigError: If nothing is recorded and no windows are given, or the value is not finite and > 0.
    """
    loaded = world_model if isinstance(world_model, LoadedWorldModel) else load_world_model(world_model)
    found = None
    if estimator == "disagreement":
        found = _calibrated_threshold(loaded) or _validation_value(loaded, step)
    if found is None:
        if windows is None:
            raise ConfigError(
                f"{loaded.path}: no reference uncertainty for {estimator!r} (no calibrated threshold or "
                "metrics.jsonl validation row, and no windows to measure on); use imagination.penalty=raw"
            )
        value = measure_batch_uncertainty(loaded.model, windows, step, estimator)
        detail = f"batch mean at forecast step {step} over {min(MEASURE_WINDOWS, windows.num_windows)} windows"
        found = (value, "measured", detail, step)
        if not (math.isfinite(value) and value > 0):  # members that never disagree (or overflow): nothing to scale by
            found = (1.0, "degenerate_measurement", f"{detail} was {value!r}; u_ref := 1, the raw penalty", step)
    value, source, detail, forecast_step = found
    if not (math.isfinite(value) and value > 0):
        raise ConfigError(
            f"{loaded.path}: reference uncertainty {value!r} ({source}: {detail}) must be finite and > 0 to normalize "
            "the penalty; use imagination.penalty=raw"
        )
    return ReferenceUncertainty(float(value), source, detail, estimator, forecast_step, UNITS[estimator])


@torch.no_grad()
def measure_batch_uncertainty(model: WorldModel, windows: WindowData, step: int, estimator: Estimator) -> float:
    """Batch-mean u at forecast ``step`` of the model's own rollout over up to :data:`MEASURE_WINDOWS` windows.

    The global torch RNG (MC-Dropout masks, random-head feedback) is forked, so measuring does not move it.

    Raises:
        ConfigError: If the windows are fewer than one or shorter than ``step`` forecast rows.
    """
    if windows.num_windows < 1 or windows.forecast < step:
        raise ConfigError(
            f"reference uncertainty: need windows with >= {step} forecast rows, got {windows.num_windows} windows of "
            f"{windows.forecast}; lower imagination.reference_step"
        )
    count = min(MEASURE_WINDOWS, windows.num_windows)
    batch = windows.batch(np.linspace(0, windows.num_windows - 1, count).round().astype(np.int64))
    values: list[torch.Tensor] = []

    def on_step(forecast_step: int, prediction: Prediction, _: int) -> None:
        if forecast_step == step:
            values.append(batch_uncertainty(uncertainty_per_sample(prediction, estimator, model.uncertainty_dims)))

    device = next(model.parameters()).device
    with torch.random.fork_rng(devices=[device] if device.type == "cuda" else []):
        autoregressive_rollout(model, batch.states, batch.actions, windows.history, step, on_step=on_step)
    return float(values[0])


def _calibrated_threshold(loaded: LoadedWorldModel) -> tuple[float, str, str, int | None] | None:
    """T of an adaptive training schedule (as the checkpoint records it, else resolved, else as configured), or
    None."""
    schedule = loaded.resolved_schedule or loaded.config.get("truncation") or {}
    if schedule.get("mode") != "adaptive":
        return None
    if loaded.threshold is not None:
        threshold = ResolvedThreshold(**loaded.threshold)
    elif isinstance(schedule.get("threshold"), int | float):  # written before checkpoints recorded the threshold
        file = schedule.get("threshold_file")
        anchor = int(schedule.get("anchor", 2)) if file else None
        threshold = ResolvedThreshold(float(schedule["threshold"]), "anchor" if file else "given", file, anchor)
    else:
        return None
    detail = f"adaptive threshold T ({threshold.describe()})"
    return threshold.value, "calibrated_threshold", detail, threshold.anchor


def _validation_value(loaded: LoadedWorldModel, step: int) -> tuple[float, str, str, int] | None:
    """The last validation row's ``world_model/val_epistemic/step_kk`` in ``metrics.jsonl`` beside the checkpoint."""
    if not loaded.path.is_file():
        return None
    path = loaded.path.parent / "metrics.jsonl"
    key = f"world_model/val_epistemic/step_{step:02d}"
    rows = [row for row in read_jsonl(path) if row.get(key) is not None] if path.is_file() else []
    if not rows:
        return None
    last = max(rows, key=lambda row: row["step"])
    return float(last[key]), "validation_metrics", f"{key} of iteration {last['step']} in {path}", step
