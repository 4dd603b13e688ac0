"""The uncertainty penalty of MOPO-PPO, ``lambda * u / u_ref`` (MOPO, Yu et al. 2020; RWM-U, Li et al. 2025).

One home for the penalty: the imagination (``mopo/imagination.py``) subtracts it from every imagined reward and
the evaluator (``mopo/sim_evaluator.py``) from every imagined return, both through :meth:`UncertaintyPenalty.__call__`.

- u (N,) is the per-env uncertainty of one imagined step, :func:`worldmodel.uncertainty.uncertainty_per_sample`
  of the model's own rollout state, so it is the quantity the trainer's truncation and calibration measure;
- u_ref is :func:`worldmodel.reference.reference_uncertainty` of the world model: one definition for every model
  type and estimator, the mean u at forecast step ``reference_step`` (2) of the final model's own rollout over
  training-split windows (:data:`worldmodel.reference.DEFINITION`), stored in the checkpoint when training ends;
- both u_ref and r_scale are resolved on the **training** split, in PPO's imagination, in the offline selection and in
  every evaluation (:func:`resolve_penalty` takes the training windows, whatever split the starts come from), so the
  penalized return an evaluation reports is the objective PPO maximized;
- ``normalized`` (default): ``penalty = lambda * u / u_ref``: u / u_ref is dimensionless and lambda is in reward
  units, lambda = 1 costs one reward unit per step at u = u_ref. ``raw``: ``penalty = lambda * u`` (lambda in
  reward per unit of u).
- ``reward_scaled``: ``penalty = lambda * r_scale * u / u_ref``, r_scale the standard deviation of the per-step
  reward over the training segments of the data (:func:`reward_scale`), so lambda is dimensionless and lambda = 1
  costs one typical reward change per step at u = u_ref, whatever the task's reward units. ``normalized`` charges
  one reward unit, which is the size of Ant's per-step reward (about 1) but 50 to 300 times ANYmal-D's (rewards of
  a few 1e-3 per step, dt-scaled terms): measured, ANYmal's penalized returns were -245 to -1767 against returns
  near 0 (RESULTS.md, claim 14).

MOPO's ``max_std`` estimator is normalized consistently: its u_ref is the same definition with the ``max_std``
estimator, measured in the same rollout (:func:`worldmodel.reference.measure_reference`).

The penalty is bounded: u enters it clipped at ``max_penalty_ratio * u_ref`` (:data:`MAX_PENALTY_RATIO` = 100 by
default), so one step costs at most ``lambda * max_penalty_ratio`` (normalized). 100 because honest rollouts stay
far below it (uncertainty time-outs use kappa of a few), while
a world model whose predictions explode (finite, but 1e30 apart) would otherwise hand PPO penalties of 1e33 whose
returns and value targets swamp every other signal. A step at the bound is still 100x worse than one at
u_ref, so the ordering PPO learns from is kept. Without u_ref (a raw penalty where none could be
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
from mopo.starts import segment_step_rewards
from worldmodel.checkpoint import LoadedWorldModel
from worldmodel.data import WindowData
from worldmodel.errors import ConfigError
from worldmodel.reference import ReferenceUncertainty, reference_uncertainty
from worldmodel.uncertainty import UNITS, Estimator

FORMULAS = {"normalized": "lambda * u / u_ref", "reward_scaled": "lambda * r_scale * u / u_ref", "raw": "lambda * u"}
"""The penalty of each mode, as every artifact that records lambda writes it."""


@dataclass(frozen=True)
class UncertaintyPenalty:
    """``lambda * u / u_ref`` (``normalized``), ``lambda * r_scale * u / u_ref`` (``reward_scaled``) or
    ``lambda * u`` (``raw``) of per-env uncertainties u (N,).

    Attributes:
        penalty_lambda: lambda (>= 0).
        mode: ``normalized``, ``reward_scaled`` or ``raw``.
        estimator: The estimator of u (``disagreement`` or ``max_std``).
        reference: u_ref; required for ``normalized``, ``reward_scaled`` and truncation, recorded when present.
        truncate_kappa: kappa of uncertainty truncation, or None.
        max_penalty_ratio: u is clipped at ``max_penalty_ratio * u_ref`` inside the penalty (finite, > 0).
        reward_scale: r_scale (finite, > 0), required for ``reward_scaled`` (:func:`reward_scale`).
    """

    penalty_lambda: float
    mode: PenaltyMode = "normalized"
    estimator: Estimator = "disagreement"
    reference: ReferenceUncertainty | None = None
    truncate_kappa: float | None = None
    max_penalty_ratio: float = MAX_PENALTY_RATIO
    reward_scale: float | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_penalty_ratio) and self.max_penalty_ratio > 0):
            raise ValueError(
                f"UncertaintyPenalty: max_penalty_ratio must be finite and > 0, got {self.max_penalty_ratio}"
            )
        if self.reference is None and (self.mode != "raw" or self.truncate_kappa is not None):
            raise ValueError("UncertaintyPenalty: a normalized penalty or truncation needs the reference u_ref")
        if self.mode == "reward_scaled" and not (
            self.reward_scale is not None and math.isfinite(self.reward_scale) and self.reward_scale > 0
        ):
            raise ValueError(
                f"UncertaintyPenalty: a reward_scaled penalty needs a finite reward_scale > 0, got {self.reward_scale}"
            )
        if self.reference is not None and self.reference.estimator != self.estimator:
            raise ValueError(
                f"UncertaintyPenalty: u is {self.estimator!r} but u_ref is {self.reference.estimator!r}; "
                "compute u_ref with the same estimator"
            )

    @property
    def scale(self) -> float:
        """The factor on u: ``lambda / u_ref`` (normalized), ``lambda * r_scale / u_ref`` (reward_scaled) or
        ``lambda`` (raw)."""
        if self.mode == "raw":
            return self.penalty_lambda
        assert self.reference is not None  # checked in __post_init__
        factor = self.penalty_lambda / self.reference.value
        if self.mode == "reward_scaled":
            assert self.reward_scale is not None  # checked in __post_init__
            factor *= self.reward_scale
        return factor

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
        """The largest penalty of one step: ``scale * max_uncertainty`` (``lambda * max_penalty_ratio`` normalized,
        times r_scale reward-scaled)."""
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
            "formula": FORMULAS[self.mode],
            "reward_scale": self.reward_scale,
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
    config: ImaginationConfig, world_model: LoadedWorldModel, train_windows: WindowData | None = None
) -> UncertaintyPenalty:
    """The penalty of an imagination config on a world model: u_ref from the checkpoint (else measured on
    ``train_windows``) and r_scale from ``train_windows``, which must be the training split (module docstring).

    Raises:
        ConfigError: If u_ref is needed and cannot be found (:func:`~worldmodel.reference.reference_uncertainty`).
    """
    needs_reference = config.penalty != "raw" or config.truncate_kappa is not None
    try:
        reference = reference_uncertainty(world_model, config.uncertainty, config.reference_step, train_windows)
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
        reward_scale(train_windows) if config.penalty == "reward_scaled" else None,
    )


def reward_scale(windows: WindowData | None) -> float:
    """r_scale: the standard deviation of the simulator's per-step reward over the rows of ``windows``' segments
    (the training split: the data the world model learned from), each segment's last row left out (it has no step).

    Raises:
        ConfigError: If there are no windows, or the dataset has no stored rewards (format 1), or too few steps.
    """
    hint = "re-collect (or import) a dataset with rewards, or set imagination.penalty=normalized"
    if windows is None:
        raise ConfigError(f"imagination.penalty=reward_scaled: needs the training data to measure r_scale; {hint}")
    dataset = windows.dataset
    rewards = segment_step_rewards(dataset, windows.segment_ids)
    if rewards is None:
        raise ConfigError(f"{dataset.path}: imagination.penalty=reward_scaled needs stored rewards; {hint}")
    if len(rewards) < 2:
        raise ConfigError(f"{dataset.path}: imagination.penalty=reward_scaled needs at least 2 steps; {hint}")
    value = float(rewards.std())
    if not (math.isfinite(value) and value > 0):
        raise ConfigError(f"{dataset.path}: the per-step rewards have no spread (std {value}); {hint}")
    return value
