"""Training losses of one predicted step: the state term (NLL, beta-NLL or MSE) and the auxiliary BCE terms.

Every term is reduced the same way: mean over the state dims that count, a per-member weighted mean over the
batch (the bootstrap counts of the single-step warm-up), then the mean over members.
"""

from __future__ import annotations

import math
from typing import Literal

import torch
import torch.nn.functional as F
from torch import Tensor

from worldmodel.model import Prediction
from worldmodel.uncertainty import mean_over_dims

StateLoss = Literal["nll", "beta_nll", "mse"]

_LOG_2PI = math.log(2.0 * math.pi)


def _weighted_mean(per_sample: Tensor, weights: Tensor | None) -> Tensor:
    """per_sample (E, B) -> scalar: per-member weighted mean over B (bootstrap counts), then mean over E."""
    if weights is None:
        return per_sample.mean()
    if weights.shape != per_sample.shape:
        raise ValueError(
            f"bootstrap weights: expected shape (E, B) = {tuple(per_sample.shape)}, got {tuple(weights.shape)}"
        )
    return ((per_sample * weights).sum(dim=1) / weights.sum(dim=1).clamp_min(1e-8)).mean()


def gaussian_nll(
    prediction: Prediction, target: Tensor, weights: Tensor | None = None, dims: Tensor | None = None
) -> Tensor:
    """Gaussian negative log-likelihood per state dim, ``0.5 * ((y - mu) / sigma)^2 + log sigma + 0.5 * log(2 pi)``.

    Args:
        prediction: Members (E, B, D).
        target: Normalized target state. Shape: (B, D).
        weights: Optional per-(member, sample) bootstrap weights (E, B).
        dims: Optional (D,) bool mask of the state dims that count (the model's informative dims).

    Returns:
        Scalar: mean over D, weighted mean over B per member, mean over E.
    """
    z = (target - prediction.mean) * torch.exp(-prediction.log_std)
    nll = 0.5 * z.square() + prediction.log_std + 0.5 * _LOG_2PI
    return _weighted_mean(mean_over_dims(nll, dims), weights)


def beta_nll(
    prediction: Prediction,
    target: Tensor,
    weights: Tensor | None = None,
    dims: Tensor | None = None,
    beta: float = 0.5,
) -> Tensor:
    """β-NLL (Seitzer et al., 2022): the Gaussian NLL per dim weighted by ``stop_grad(sigma^(2 beta))``.

    With plain NLL the mean's gradient is scaled by 1/sigma^2, so dims the model finds nearly deterministic
    (on Ant: contact forces that are zero almost always) shrink their sigma and dominate the gradient while the
    means of the others barely move. beta = 0.5 balances the two; beta = 1 gives the mean the MSE gradient.
    Reduced like :func:`gaussian_nll`.
    """
    z = (target - prediction.mean) * torch.exp(-prediction.log_std)
    nll = 0.5 * z.square() + prediction.log_std + 0.5 * _LOG_2PI
    weight = torch.exp(2.0 * beta * prediction.log_std).detach()
    return _weighted_mean(mean_over_dims(nll * weight, dims), weights)


def mse(prediction: Prediction, target: Tensor, weights: Tensor | None = None, dims: Tensor | None = None) -> Tensor:
    """Squared error of every member's mean, reduced like :func:`gaussian_nll`. target (B, D), weights (E, B)."""
    return _weighted_mean(mean_over_dims((target - prediction.mean).square(), dims), weights)


def state_loss(
    prediction: Prediction,
    target: Tensor,
    kind: StateLoss = "nll",
    weights: Tensor | None = None,
    dims: Tensor | None = None,
) -> Tensor:
    """The state term of one predicted step: :func:`gaussian_nll` (``nll``), :func:`beta_nll` or :func:`mse`.

    Args:
        prediction: Members (E, B, D).
        target: Normalized target state (B, D).
        kind: ``nll``, ``beta_nll`` (beta 0.5) or ``mse``.
        weights: Optional bootstrap weights (E, B).
        dims: Optional (D,) bool mask of the state dims that count.
    """
    if kind == "beta_nll":
        return beta_nll(prediction, target, weights, dims)
    return (gaussian_nll if kind == "nll" else mse)(prediction, target, weights, dims)


def auxiliary_losses(
    prediction: Prediction,
    target_termination: Tensor | None = None,
    target_contacts: Tensor | None = None,
    weights: Tensor | None = None,
) -> dict[str, Tensor]:
    """Named auxiliary terms (BCE with logits, reduced like the state term) of one predicted step.

    Args:
        prediction: Members with ``termination_logit`` (E, B) and/or ``contact_logits`` (E, B, C).
        target_termination: (B,) bool/float; used when the model has a termination head.
        target_contacts: (B, C) in {0, 1}; used when the model has a contact head.
        weights: Optional bootstrap weights (E, B).

    Returns:
        ``termination`` and/or ``contacts`` scalars, only for heads that exist and targets that are given.
    """
    losses = {}
    if prediction.termination_logit is not None and target_termination is not None:
        target = target_termination.to(prediction.termination_logit.dtype).expand_as(prediction.termination_logit)
        bce = F.binary_cross_entropy_with_logits(prediction.termination_logit, target, reduction="none")
        losses["termination"] = _weighted_mean(bce, weights)
    if prediction.contact_logits is not None and target_contacts is not None:
        target = target_contacts.to(prediction.contact_logits.dtype).expand_as(prediction.contact_logits)
        bce = F.binary_cross_entropy_with_logits(prediction.contact_logits, target, reduction="none")
        losses["contacts"] = _weighted_mean(bce.mean(dim=-1), weights)
    return losses
