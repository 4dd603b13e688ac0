"""Validation during world-model training: open-loop error and uncertainty per forecast step, full horizon.

Every validation of a run rolls the model over the same fixed subset of validation windows for the full
forecast horizon, never truncated, so the curves of one run, and of runs that truncate differently, compare
step by step. The metrics come from :func:`~worldmodel.evaluation.evaluate.rollout_errors`, as ``mopo eval-wm``'s do.
"""

from __future__ import annotations

import numpy as np
import torch

from worldmodel.data.windows import DataConfig, WindowData, chunked
from worldmodel.evaluation.evaluate import rollout_errors
from worldmodel.model.network import WorldModel


def validation_metrics(
    model: WorldModel,
    windows: WindowData,
    window_ids: np.ndarray,
    data: DataConfig,
    batch_size: int,
    layout: dict[str, tuple[int, int]],
    device: torch.device,
) -> dict[str, float]:
    """Validation RMSE (normalized units) and uncertainty per forecast step, full horizon, no truncation.

    Args:
        model: The world model (evaluated in eval mode; its training mode comes back afterwards).
        windows: The validation windows.
        window_ids: The fixed subset of them evaluated. Shape: (V,).
        data: The data section (history and forecast lengths).
        batch_size: Windows per evaluated batch.
        layout: Named state slices of the dataset, name -> (start, stop).
        device: The model's device, whose RNG is kept out of the training stream.

    Returns:
        ``world_model/val_rmse_mean``, ``val_rmse_last``, ``val_epistemic_mean`` and, per forecast step k,
        ``val_rmse/step_kk``, ``val_epistemic/step_kk`` and ``val_aleatoric/step_kk`` (all ``world_model/``).
    """
    history, horizon = data.history, data.forecast
    batches = (windows.batch(ids) for ids in chunked(window_ids, batch_size))
    # Validation draws (dropout masks, random-head feedback) must not move the training RNG stream, or a
    # run resumed with another log.eval_interval would no longer continue as if never stopped.
    devices = [device] if device.type == "cuda" else []
    with torch.random.fork_rng(devices=devices):
        errors = rollout_errors(model, batches, history, horizon, layout)
    metrics = {
        "world_model/val_rmse_mean": float(errors.rmse.mean()),
        "world_model/val_rmse_last": float(errors.rmse[-1]),
        "world_model/val_epistemic_mean": float(errors.epistemic.mean()),
    }
    for step in range(horizon):
        metrics[f"world_model/val_rmse/step_{step + 1:02d}"] = float(errors.rmse[step])
        metrics[f"world_model/val_epistemic/step_{step + 1:02d}"] = float(errors.epistemic[step])
        metrics[f"world_model/val_aleatoric/step_{step + 1:02d}"] = float(errors.aleatoric[step])
    return metrics
