"""The uncertainty penalty of MOPO-PPO, ``lambda * u / u_ref`` (MOPO, Yu et al. 2020; RWM-U, Li et al. 2025).

One home for the penalty: the imagination (``mopo/imagination.py``) subtracts it from every imagined reward and
the evaluator (``mopo/evaluate.py``) from every imagined return, both through :meth:`UncertaintyPenalty.__call__`.

- u (N,) is the per-env uncertainty of one imagined step, :func:`worldmodel.uncertainty.uncertainty_per_sample`
  of the model's own rollout state, so it is the quantity the trainer's truncation and calibration measure;
- u_ref is :func:`worldmodel.reference.reference_uncertainty` of the world model (its calibrated threshold T,
  else its validation u at ``reference_step``, else measured), in the same units as u;
- ``normalized`` (default): ``penalty = lambda * u / u_ref``: dimensionless, lambda = 1 costs one reward unit per
  step at the calibrated uncertainty. ``raw``: ``penalty = lambda * u`` (lambda in reward per unit of u).

MOPO's ``max_std`` estimator is normalized consistently: there is no recorded max_std of training, so its u_ref
is measured on the world model's windows with the same rollout and at the same forecast step as a measured
disagreement u_ref (:func:`worldmodel.reference.measure_batch_uncertainty`).

The penalty is bounded: u enters it clipped at ``max_penalty_ratio * u_ref`` (:data:`MAX_PENALTY_RATIO` = 100 by
default), so one step costs at most ``lambda * max_penalty_ratio`` (normalized). 100 because honest rollouts stay
far below it (the trainer's truncation stops at u = T, ratio 1, and uncertainty time-outs use kappa of a few), while
a world model whose predictions explode (finite, but 1e30 apart) would otherwise hand PPO penalties of 1e33 whose
returns and value targets swamp every other signal. A step at the bound is still 100x worse than one at the
calibrated uncertainty, so the ordering PPO learns from is kept. Without u_ref (a raw penalty where none could be
found) u is not clipped.

Uncertainty truncation (``truncate_kappa`` = kappa) ends an imagined episode as a time-out at the first step
with ``u > kappa * u_ref`` (:attr:`UncertaintyPenalty.truncation_threshold`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor

from mopo.imagination_config import MAX_PENALTY_RATIO, ImaginationConfig, PenaltyMode
from worldmodel.checkpoint import LoadedWorldModel
from worldmodel.config import ConfigError
from worldmodel.data import WindowData
from worldmodel.reference import ReferenceUncertainty, reference_uncertainty
from worldmodel.uncertainty import UNITS, Estimator


@dataclass(frozen=True)
class UncertaintyPenalty:
    """``lambda * u / u_ref`` (``normalized``) or ``lambda * u`` (``raw``) of per-env uncertainties u (N,).

    Attributes:
        penalty_lambda: lambda (>= 0).
        mode: ``normalized`` or ``raw``.
        estimator: The estimator of u (``disagreement`` or ``max_std``).
        reference: u_ref; required for ``normalized`` and for truncation, recorded when present.
        truncate_kappa: kappa of uncertainty truncation, or None.
        max_penalty_ratio: u is clipped at ``max_penalty_ratio * u_ref`` inside the penalty (finite, > 0).
    """

    penalty_lambda: float
    mode: PenaltyMode = "normalized"
    estimator: Estimator = "disagreement"
    reference: ReferenceUncertainty | None = None
    truncate_kappa: float | None = None
    max_penalty_ratio: float = MAX_PENALTY_RATIO

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_penalty_ratio) and self.max_penalty_ratio > 0):
            raise ValueError(
                f"UncertaintyPenalty: max_penalty_ratio must be finite and > 0, got {self.max_penalty_ratio}"
            )
        if self.reference is None and (self.mode == "normalized" or self.truncate_kappa is not None):
            raise ValueError("UncertaintyPenalty: a normalized penalty or truncation needs the reference u_ref")
        if self.reference is not None and self.reference.estimator != self.estimator:
            raise ValueError(
                f"UncertaintyPenalty: u is {self.estimator!r} but u_ref is {self.reference.estimator!r}; "
                "compute u_ref with the same estimator"
            )

    @property
    def scale(self) -> float:
        """The factor on u: ``lambda / u_ref`` (normalized) or ``lambda`` (raw)."""
        if self.mode == "normalized":
            assert self.reference is not None  # checked in __post_init__
            return self.penalty_lambda / self.reference.value
        return self.penalty_lambda

    @property
    def truncation_threshold(self) -> float | None:
        """``kappa * u_ref`` in the units of u, or None when truncation is off."""
        if self.truncate_kappa is None:
            return None
        assert self.reference is not None  # checked in __post_init__
        return self.truncate_kappa * self.reference.value

    @property
    def max_uncertainty(self) -> float:
        """The bound on u inside the penalty, ``max_penalty_ratio * u_ref`` (units of u); inf without u_ref."""
        return math.inf if self.reference is None else self.max_penalty_ratio * self.reference.value

    @property
    def max_penalty(self) -> float:
        """The largest penalty of one step: ``scale * max_uncertainty`` (``lambda * max_penalty_ratio`` normalized)."""
        return 0.0 if self.penalty_lambda == 0 else self.scale * self.max_uncertainty

    def clipped(self, uncertainty_per_env: Tensor) -> Tensor:
        """Where u exceeds :attr:`max_uncertainty` (bool, same shape)."""
        return uncertainty_per_env > self.max_uncertainty

    def __call__(self, uncertainty_per_env: Tensor) -> Tensor:
        """The penalty of every env (or step), ``scale * min(u, max_uncertainty)``: same shape as the input."""
        return self.scale * torch.clamp(uncertainty_per_env, max=self.max_uncertainty)

    def relative(self, uncertainty_per_env: Tensor) -> Tensor | None:
        """u / u_ref (dimensionless), or None without a reference."""
        return None if self.reference is None else uncertainty_per_env / self.reference.value

    def describe(self) -> dict[str, Any]:
        """Plain data for every artifact that records lambda."""
        return {
            "penalty_lambda": self.penalty_lambda,
            "mode": self.mode,
            "formula": "lambda * u / u_ref" if self.mode == "normalized" else "lambda * u",
            "estimator": self.estimator,
            "units": UNITS[self.estimator],
            "u_ref": None if self.reference is None else self.reference.value,
            "u_ref_source": None if self.reference is None else self.reference.to_dict(),
            "truncate_kappa": self.truncate_kappa,
            "truncation_threshold": self.truncation_threshold,
            "max_penalty_ratio": self.max_penalty_ratio,
            "max_penalty": self.max_penalty,
        }


def resolve_penalty(
    config: ImaginationConfig, world_model: LoadedWorldModel, windows: WindowData | None = None
) -> UncertaintyPenalty:
    """The penalty of an imagination config on a world model (u_ref looked up or measured on ``windows``).

    Raises:
        ConfigError: If u_ref is needed and cannot be found (:func:`~worldmodel.reference.reference_uncertainty`).
    """
    needs_reference = config.penalty == "normalized" or config.truncate_kappa is not None
    try:
        reference = reference_uncertainty(world_model, config.uncertainty, config.reference_step, windows)
    except ConfigError:
        if needs_reference:
            raise
        reference = None  # a raw penalty without truncation needs no u_ref; it is only recorded when found
    return UncertaintyPenalty(
        config.penalty_lambda,
        config.penalty,
        config.uncertainty,
        reference,
        config.truncate_kappa,
        config.max_penalty_ratio,
    )
