"""The reference uncertainty u_ref of a trained world model: the scale u is divided by in the MOPO penalty (u / u_ref
is dimensionless).

The imagination's penalty is ``lambda * u / u_ref`` (``mopo/penalty.py``). u_ref has **one definition** for every
model type (adaptive, fixed, RWM-U, MC dropout) and both estimators (:data:`DEFINITION`):

    u_ref = the mean over training-split windows of the per-sample u at forecast step ``step`` (default 2) of the
    final model's own rollout (:func:`~worldmodel.rollout.autoregressive_rollout`, the trainer's, the
    validation's and the imagination's rollout), with the estimator of the penalty's u.

Why this one: it is measured on the model the policy is trained on (not the warm-up threshold T, which on Ant was
16 times the trained model's u, nor the validation split, which the simulator evaluation's starts come from), on
the data the model and the policy learn from, with the same rollout and estimator as the imagination's u, so
``u / u_ref = 1`` means "as uncertain as the final model is two steps into the data it was trained on", the same
thing for every model type. The mean and not a quantile: u's batch mean is what the trainer's truncation and
the validation report, so the two read alike. Step 2 is the paper's calibration anchor.

:func:`measure_reference` computes it, at every forecast step and for both estimators in one rollout, over up to
:data:`MEASURE_WINDOWS` evenly spaced windows with the global RNG forked and seeded :data:`MEASURE_SEED`
(MC-Dropout masks, random-head feedback), so it is deterministic. The trainer stores the result in the checkpoint
when training ends (``reference_uncertainty``, source ``checkpoint``); a checkpoint without it (written before this
definition, or mid-run) gets it from the same function on the training windows when its penalty is resolved
(source ``measured_at_load``, measured again at every resolution: nothing is cached on a loaded model whose
network a caller may swap). A measurement of 0 or a non-finite one
(members that never disagree, e.g. a test model with zeroed heads, or that overflow) gives u_ref = 1 with source
``degenerate_measurement``: the penalty is then the raw one, and says so.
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
from worldmodel.model import Prediction, WorldModel
from worldmodel.rollout import autoregressive_rollout
from worldmodel.uncertainty import UNITS, Estimator, batch_uncertainty, uncertainty_per_sample

MEASURE_WINDOWS = 256
"""Windows u_ref averages over: evenly spaced over the training split, so it is deterministic."""

MEASURE_SEED = 0
"""Seed of the forked global RNG during the measurement (MC-Dropout masks, random-head feedback)."""

SPLIT = "train"
"""The split u_ref is measured on: the data the world model and the policy learn from."""

DEFINITION = "mean over training-split windows of u at forecast step k of the final model's own rollout"
"""One line of :func:`measure_reference`'s definition, recorded with every lambda."""

ESTIMATORS: tuple[Estimator, ...] = ("disagreement", "max_std")
"""The estimators a stored reference holds (every one the penalty may use)."""


@dataclass(frozen=True)
class ReferenceUncertainty:
    """u_ref and where it came from.

    Attributes:
        value: u_ref (> 0), in the estimator's units.
        source: ``checkpoint`` (stored when training ended), ``measured_at_load`` or ``degenerate_measurement``.
        detail: One line naming the windows (and the checkpoint) it was measured on.
        estimator: ``disagreement`` or ``max_std``.
        forecast_step: The forecast step k of the value.
        units: The estimator's quantity and units.
        split: The split it was measured on (always :data:`SPLIT`).
        definition: :data:`DEFINITION`.
    """

    value: float
    source: str
    detail: str
    estimator: Estimator
    forecast_step: int | None
    units: str
    split: str = SPLIT
    definition: str = DEFINITION

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@torch.no_grad()
def measure_reference(model: WorldModel, windows: WindowData, steps: int | None = None) -> dict[str, Any]:
    """The reference record of a model on its training ``windows`` (module docstring): batch-mean u at every
    forecast step 1..``steps`` (None: the windows' F) for every estimator of :data:`ESTIMATORS`. The value at step
    k does not depend on ``steps`` (the rollout is autoregressive and its RNG seeded).

    The model is rolled out as it is (the caller puts it in eval mode); the global torch RNG is forked, so
    measuring does not move it.

    Returns:
        ``definition``, ``split``, ``windows`` (how many were averaged) and ``values``
        (``{estimator: [u at step 1, ..., u at step F]}``), plain data for the checkpoint.

    Raises:
        ConfigError: If there are no windows or they have fewer than ``steps`` (or no) forecast rows.
    """
    steps = windows.forecast if steps is None else steps
    if windows.num_windows < 1 or not 1 <= steps <= windows.forecast:
        raise ConfigError(
            f"reference uncertainty: need windows with >= {max(steps, 1)} forecast rows, got {windows.num_windows} "
            f"windows of {windows.forecast}; lower imagination.reference_step"
        )
    count = min(MEASURE_WINDOWS, windows.num_windows)
    batch = windows.batch(np.linspace(0, windows.num_windows - 1, count).round().astype(np.int64))
    values: dict[str, list[float]] = {estimator: [] for estimator in ESTIMATORS}

    def on_step(forecast_step: int, prediction: Prediction, _: int) -> None:
        for estimator in ESTIMATORS:
            u = uncertainty_per_sample(prediction, estimator, model.uncertainty_dims)
            values[estimator].append(float(batch_uncertainty(u)))

    device = next(model.parameters()).device
    with torch.random.fork_rng(devices=[device] if device.type == "cuda" else []):
        torch.manual_seed(MEASURE_SEED)
        autoregressive_rollout(model, batch.states, batch.actions, windows.history, steps, on_step=on_step)
    return {"definition": DEFINITION, "split": SPLIT, "windows": count, "values": values}


def reference_uncertainty(
    world_model: LoadedWorldModel | str | Path,
    estimator: Estimator = "disagreement",
    step: int = 2,
    windows: WindowData | None = None,
) -> ReferenceUncertainty:
    """u_ref of a world model at forecast ``step`` (module docstring): the checkpoint's stored value, else
    :func:`measure_reference` on ``windows`` up to ``step``.

    Args:
        world_model: A loaded world model, or its run folder / checkpoint file.
        estimator: The estimator of the u it scales.
        step: Forecast step k (1-based; 2 = the paper's anchor).
        windows: The **training** windows (``history + forecast`` rows, ``forecast >= step``), measured on when the
            checkpoint stores no reference.

    Raises:
        ConfigError: If nothing is stored and no windows are given, or the step lies beyond the windows' forecast.
    """
    loaded = world_model if isinstance(world_model, LoadedWorldModel) else load_world_model(world_model)
    record, source = loaded.reference, "checkpoint"
    if record is None or len(record["values"].get(estimator, [])) < step:
        if windows is None:
            raise ConfigError(
                f"{loaded.path}: the checkpoint stores no reference uncertainty at forecast step {step} and no "
                "training windows were given to measure it on; pass the training split or use imagination.penalty=raw"
            )
        record, source = measure_reference(loaded.model, windows, step), "measured_at_load"
    value = record["values"][estimator][step - 1]
    where = "stored in the checkpoint when training ended" if source == "checkpoint" else f"measured on {loaded.path}"
    detail = f"batch mean at forecast step {step} over {record['windows']} {record['split']} windows, {where}"
    if not (math.isfinite(value) and value > 0):  # members that never disagree (or overflow): nothing to scale by
        value, source, detail = 1.0, "degenerate_measurement", f"{detail} was {value!r}; u_ref := 1, the raw penalty"
    return ReferenceUncertainty(float(value), source, detail, estimator, step, UNITS[estimator], record["split"])
