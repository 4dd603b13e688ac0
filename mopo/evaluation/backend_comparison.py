"""Two rollouts of one policy from the same starts, compared: returns, the imagined-to-sim gap and state RMSE.

:class:`Rollout` is what :meth:`mopo.evaluation.sim_evaluator.SimEvaluator.rollout` records on one backend;
:func:`compare` sets an imagined rollout beside a simulated one and gives the :class:`EvaluationResult` that ``mopo
evaluate`` writes (``sim_eval/iteration_NNNNNN.json`` of ``mopo train-policy``):

- per side: the return (task reward over the taken steps), episode length, termination fraction and reward per
  step; on the imagined side also the return with the penalty ``penalty(u)`` of every taken step and mean ``u``;
- the gap ``imagined - simulated`` of the returns, penalized and not (the paper's imagined-to-sim gap);
- the per-step state RMSE in z-scored units (the world model's normalizer) over the starts alive on both sides at
  that step, overall and per named state group of the task's layout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import torch
from torch import Tensor

from envs.tasks.task import Task
from mopo.imagination.episodes import END_CAUSES
from mopo.imagination.penalty import UncertaintyPenalty
from worldmodel.data.normalizer import Normalizer
from worldmodel.model.uncertainty import UNITS


@dataclass
class Rollout:
    """N rollouts of H steps on one backend.

    Attributes:
        states: Raw states s_0 .. s_H. Shape: (H + 1, N, D).
        rewards: Task reward of step t. Shape: (H, N).
        uncertainty: u of step t. Shape: (H, N).
        alive: Step t was taken before the env terminated (the terminating step included). Shape: (H, N) bool.
        terminated: The env terminated within H steps. Shape: (N,) bool.
        native_rewards: The simulator's own reward, when the backend reports it. Shape: (H, N) or None.
        end_cause: Why each env terminated, an index into :data:`mopo.imagination.episodes.END_CAUSES` (the simulator's
            own rule counts as ``task_terminations``), -1 where it did not. Shape: (N,) int64, or None.
        reward_terms: The task's named reward terms of step t, which sum to ``rewards``: name -> (H, N), or None.
    """

    states: Tensor
    rewards: Tensor
    uncertainty: Tensor
    alive: Tensor
    terminated: Tensor
    native_rewards: Tensor | None = None
    end_cause: Tensor | None = None
    reward_terms: dict[str, Tensor] | None = None

    @property
    def lengths(self) -> Tensor:
        """Steps taken per env, (N,) int64."""
        return self.alive.sum(dim=0)

    def returns(self, penalty: UncertaintyPenalty | None = None) -> Tensor:
        """Sum over taken steps of ``reward - penalty(u)`` (no penalty when None), (N,)."""
        rewards = self.rewards if penalty is None else self.rewards - penalty(self.uncertainty)
        return (rewards * self.alive).sum(dim=0)

    def term_returns(self) -> dict[str, float]:
        """Each reward term summed over the taken steps, mean over the envs (empty without terms)."""
        terms = self.reward_terms or {}
        return {name: float((value * self.alive).sum(dim=0).mean()) for name, value in terms.items()}


@dataclass
class EvaluationResult:
    """Imagination vs simulation from the same starts; :meth:`to_dict` is the JSON report."""

    imagined: dict[str, Any]
    simulated: dict[str, Any]
    gap: dict[str, Any]
    state_rmse: dict[str, Any]
    per_start: dict[str, list]
    setup: dict[str, Any]
    behaviour: dict[str, Any] | None = None
    provenance: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """Plain, JSON-safe data (NaN becomes null)."""
        return json_safe(
            {
                "setup": self.setup,
                "imagined": self.imagined,
                "simulated": self.simulated,
                "gap": self.gap,
                "state_rmse": self.state_rmse,
                "behaviour": self.behaviour,
                "per_start": self.per_start,
                "provenance": self.provenance,
            }
        )

    def metrics(self, prefix: str = "sim/") -> dict[str, float]:
        """Flat scalars for a :class:`~worldmodel.base.metrics.MetricLogger` (e.g. ``sim/return``, ``sim/gap``)."""
        return {
            f"{prefix}return": self.simulated["return_mean"],
            f"{prefix}episode_length": self.simulated["episode_length_mean"],
            f"{prefix}terminated_fraction": self.simulated["terminated_fraction"],
            f"{prefix}imagined_return": self.imagined["return_mean"],
            f"{prefix}imagined_penalized_return": self.imagined["penalized_return_mean"],
            f"{prefix}imagined_episode_length": self.imagined["episode_length_mean"],
            f"{prefix}imagined_uncertainty": self.imagined["uncertainty_mean"],
            f"{prefix}gap": self.gap["return"],
            f"{prefix}gap_penalized": self.gap["penalized_return"],
            f"{prefix}state_rmse_mean": self.state_rmse["mean"],
        }


def compare(
    imagined: Rollout, simulated: Rollout, normalizer: Normalizer, task: Task, penalty: UncertaintyPenalty
) -> EvaluationResult:
    """Returns, gap, lengths and per-step z-scored state RMSE of two rollouts from the same starts; the imagined
    penalized return subtracts ``penalty(u)`` of every taken step."""
    imagined_returns, simulated_returns = imagined.returns(), simulated.returns()
    penalized = imagined.returns(penalty)
    return EvaluationResult(
        imagined=_side_summary(imagined, penalty),
        simulated=_side_summary(simulated, None),
        gap={
            "return": float((imagined_returns - simulated_returns).mean()),
            "penalized_return": float((penalized - simulated_returns).mean()),
            "relative": float(
                (imagined_returns - simulated_returns).mean() / simulated_returns.abs().mean().clamp(min=1e-8)
            ),
            "by_term": _gap_by_term(imagined, simulated),
        },
        state_rmse=_state_rmse(imagined, simulated, normalizer, task),
        per_start={
            "imagined_return": imagined_returns.tolist(),
            "imagined_penalized_return": penalized.tolist(),
            "simulated_return": simulated_returns.tolist(),
            "imagined_length": imagined.lengths.tolist(),
            "simulated_length": simulated.lengths.tolist(),
            "imagined_terminated": imagined.terminated.tolist(),
            "simulated_terminated": simulated.terminated.tolist(),
        },
        setup={},
    )


def _gap_by_term(imagined: Rollout, simulated: Rollout) -> dict[str, float]:
    """Imagined minus simulated return of each reward term the two sides share. The terms sum to the return, so
    these sum to ``gap["return"]``: they say which part of the reward the world model over- or under-predicts."""
    imagined_terms, simulated_terms = imagined.term_returns(), simulated.term_returns()
    return {name: imagined_terms[name] - simulated_terms[name] for name in imagined_terms if name in simulated_terms}


def _side_summary(rollout: Rollout, penalty: UncertaintyPenalty | None) -> dict[str, Any]:
    """Return, each reward term's return, length, termination and reward per step of one side; with ``penalty`` (the
    imagined side) also the penalized return and ``u`` (mean, per step, estimator and units)."""
    returns = rollout.returns()
    steps = rollout.alive.sum()
    summary = {
        "return_mean": float(returns.mean()),
        "return_std": float(returns.std(unbiased=False)),
        "episode_length_mean": float(rollout.lengths.float().mean()),
        "terminated_fraction": float(rollout.terminated.float().mean()),
        "terminations_by_cause": _terminations_by_cause(rollout),
        "reward_per_step": float((rollout.rewards * rollout.alive).sum() / steps.clamp(min=1)),
        "term_returns": rollout.term_returns(),
    }
    if penalty is not None:
        summary["penalized_return_mean"] = float(rollout.returns(penalty).mean())
        summary["uncertainty_mean"] = float((rollout.uncertainty * rollout.alive).sum() / steps.clamp(min=1))
        summary["uncertainty_estimator"] = penalty.estimator
        summary["uncertainty_units"] = UNITS[penalty.estimator]
        summary["uncertainty_per_step"] = _masked_mean(rollout.uncertainty, rollout.alive)
    if rollout.native_rewards is not None:
        summary["native_return_mean"] = float((rollout.native_rewards * rollout.alive).sum(dim=0).mean())
    return summary


def _terminations_by_cause(rollout: Rollout) -> dict[str, int]:
    """How many envs terminated for each cause (the termination causes of
    :data:`mopo.imagination.episodes.END_CAUSES`)."""
    names = [name for name in END_CAUSES if name.endswith("_terminations")]
    if rollout.end_cause is None:  # a backend without causes terminates by the task's rule
        return {name: int(rollout.terminated.sum()) if name == "task_terminations" else 0 for name in names}
    counts = torch.bincount(rollout.end_cause[rollout.end_cause >= 0], minlength=len(END_CAUSES)).tolist()
    return {name: int(counts[END_CAUSES.index(name)]) for name in names}


def _state_rmse(imagined: Rollout, simulated: Rollout, normalizer: Normalizer, task: Task) -> dict[str, Any]:
    """Per-step, overall and per-group z-scored state RMSE over the starts alive on both sides."""
    both = imagined.alive & simulated.alive  # (H, N)
    z_imagined = normalizer.normalize_states(imagined.states[1:])
    z_simulated = normalizer.normalize_states(simulated.states[1:])
    squared = (z_imagined - z_simulated).square()  # (H, N, D)
    squared = torch.where(both.unsqueeze(-1), squared, torch.zeros_like(squared))
    groups = {name: _masked_rmse(squared[..., part].mean(dim=-1), both) for name, part in task.layout.slices.items()}
    valid = both.sum(dim=1)
    total = float(squared.mean(dim=-1).sum() / valid.sum().clamp(min=1))
    return {
        "per_step": _masked_rmse(squared.mean(dim=-1), both),
        "mean": math.sqrt(total) if valid.sum() > 0 else math.nan,
        "groups": groups,
        "valid_starts": valid.tolist(),
        "units": "z-scored (world model normalizer), over starts alive on both sides",
    }


def _masked_rmse(squared: Tensor, mask: Tensor) -> list[float]:
    """sqrt of the mean over the masked envs of each step; (H, N), (H, N) bool -> H floats (NaN where none)."""
    counts = mask.sum(dim=1)
    sums = (squared * mask).sum(dim=1)
    return [math.sqrt(float(s) / int(c)) if int(c) > 0 else math.nan for s, c in zip(sums, counts, strict=True)]


def _masked_mean(values: Tensor, mask: Tensor) -> list[float]:
    """Mean over the masked envs of each step; (H, N), (H, N) bool -> H floats (NaN where none)."""
    counts = mask.sum(dim=1)
    sums = (values * mask).sum(dim=1)
    return [float(s) / int(c) if int(c) > 0 else math.nan for s, c in zip(sums, counts, strict=True)]


def json_safe(value: Any) -> Any:
    """Nested dicts, lists and tuples with every non-finite float replaced by None (strict JSON has no NaN)."""
    if isinstance(value, dict):
        return {key: json_safe(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(item) for item in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
