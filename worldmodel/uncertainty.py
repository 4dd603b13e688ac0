"""Uncertainty of a :class:`~worldmodel.model.Prediction` (paper, Method: Epistemic Uncertainty Estimation).

Members are ensemble heads or MC-Dropout passes; both arrive as ``(E, B, D)``, so one code path serves both.
The reductions are defined here once and used everywhere (trainer truncation, metrics, imagination penalty):

- over members: *population* variance (``unbiased=False``, divide by E), the spread of the E means themselves;
- over state dims: the **mean** over D (so thresholds do not scale with the state dimension), or over the dims a
  ``dims`` mask selects: a model with ``model.uncertainty_dims: informative`` passes its
  :attr:`~worldmodel.model.WorldModel.uncertainty_dims`, the dims its loss uses (:func:`mean_over_dims`, the
  reduction the losses use too);
- over the batch: the **mean** over B (:func:`batch_uncertainty`), the quantity adaptive truncation tests
  against its threshold T.

Names: a per-sample value ``(B,)`` (per window in training, per env in imagination) is an ``uncertainty_per_*``;
its batch mean (a scalar) is a ``batch_mean_uncertainty``. :data:`UNITS` states each estimator's quantity and
units; every logged or recorded u names its estimator and carries these units.
"""

from __future__ import annotations

from typing import Literal

import torch
from torch import Tensor

from worldmodel.model import Prediction

Estimator = Literal["disagreement", "max_std"]
"""``disagreement``: :func:`epistemic` (the paper's estimator, the one adaptive truncation and calibration use);
``max_std``: :func:`max_predicted_std` (MOPO's)."""

UNITS: dict[str, str] = {
    "disagreement": "population variance over the E members of the normalized (z-scored) predicted means, mean over "
    "the D state dims (the informative ones where model.uncertainty_dims is informative), per sample (z-units^2)",
    "max_std": "max over the E members of the Euclidean norm over the D state dims (the informative ones where "
    "model.uncertainty_dims is informative) of the predicted std, per sample (z-units)",
}
"""What each estimator measures and in which units (recorded with every u)."""


def mean_over_dims(values: Tensor, dims: Tensor | None = None) -> Tensor:
    """(..., D) -> (...): mean over the state dims the (D,) bool mask ``dims`` selects (all D when None)."""
    if dims is None:
        return values.mean(dim=-1)
    return (values * dims).sum(dim=-1) / dims.sum().clamp_min(1)


def epistemic_per_dim(prediction: Prediction) -> Tensor:
    """Disagreement of the members per state dim: population variance over E of the means.

    Args:
        prediction: Members' means (E, B, D).

    Returns:
        (B, D).
    """
    means = prediction.mean
    # Written out rather than ``means.var(dim=0, unbiased=False)``: same value, but torch's CPU var kernel over
    # the leading dim of a (5, 4096, 105) tensor took 82 ms against 2.3 ms for this (measured on 2 cores).
    return (means - means.mean(dim=0)).square().mean(dim=0)


def epistemic(prediction: Prediction, dims: Tensor | None = None) -> Tensor:
    """Disagreement of the members: :func:`epistemic_per_dim` averaged over the state dims (all D, or the (D,) bool
    mask ``dims``), (B,)."""
    return mean_over_dims(epistemic_per_dim(prediction), dims)


def aleatoric(prediction: Prediction) -> Tensor:
    """Predicted noise: mean over members and state dims of the predicted variance ``exp(2 log_std)``.

    Returns:
        (B,).
    """
    return torch.exp(2.0 * prediction.log_std).mean(dim=(0, 2))


def batch_uncertainty(uncertainty: Tensor) -> Tensor:
    """Mean over the batch of a per-sample uncertainty (B,) -> scalar tensor (still on its device)."""
    return uncertainty.mean()


def max_predicted_std(prediction: Prediction, dims: Tensor | None = None) -> Tensor:
    """MOPO penalty: max over members of the Euclidean norm over the state dims (all D, or the (D,) bool mask
    ``dims``) of the predicted std.

    Returns:
        (B,).
    """
    std = torch.exp(prediction.log_std)
    return torch.linalg.vector_norm(std if dims is None else std * dims, dim=-1).amax(dim=0)


def uncertainty_per_sample(prediction: Prediction, estimator: Estimator, dims: Tensor | None = None) -> Tensor:
    """The estimator's u of every sample: :func:`epistemic` or :func:`max_predicted_std`.

    Args:
        prediction: Members (E, B, D).
        estimator: ``disagreement`` or ``max_std``.
        dims: (D,) bool mask of the state dims u is taken over (the model's
            :attr:`~worldmodel.model.WorldModel.uncertainty_dims`); None: all D.

    Returns:
        (B,).
    """
    return (epistemic if estimator == "disagreement" else max_predicted_std)(prediction, dims)
