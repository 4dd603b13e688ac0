"""The rules of one imagined step, as batched tensor functions (steps 2, 3, 5 and 6 of :mod:`mopo.imagination.env`).

:class:`~mopo.imagination.env.ImaginationEnv` holds the state and runs them in order; each is one batched operation
over all N envs and all E members:

2. select (:func:`select_state`): the state the policy observes, per ``prediction``. With member streams every
   stream continues from its own prediction and ``random_head`` observes the drawn member's stream, ``mean`` the
   mean over streams, ``sample`` a sample of the drawn member's Gaussian, which then *is* that member's stream
   state (its trajectory goes on from the sample; the other streams from their means). With one stream the
   observed state is what the model is fed next (``random_head``: the drawn member's mean; ``mean``; ``sample``).
3. guard (:class:`StateGuard`): a non-finite observed state or u keeps the current state (``nonfinite``); a
   finite state outside the data's range (per dim ``[min - m w, max + m w]``, ``w = max(max - min, std)``,
   ``m = range_margin``) is ``out_of_range``. Either way the prediction is rejected: its u is not used but set to
   the penalty's bound ``max_penalty_ratio * u_ref`` (leaving the data costs as much as the most uncertain accepted
   step; 0 where there is no u_ref), and the episode ends. Observed and stream states are clamped into that range,
   so PPO never sees NaN, Inf or an unbounded reward; in-range states are unchanged.
   How it ends (``rejected_end``): ``time_out`` (default) ends it as a time-out, which PPO bootstraps with the
   value of the state the policy acted in, and the step earns the data's worst per-step reward instead of the
   task's reward of a state the model is not trusted on (:func:`rejected_reward`). So a policy that leaves the data
   keeps the value it had and pays the worst step the data shows on top, and leaving is never cheaper than
   staying, at any lambda including 0. With ``termination`` (the earlier rule) the rejected step is terminal:
   its future is cut to 0, which at lambda = 0 is a free exit from every episode whose rewards are still negative
   (an untrained ANYmal policy's are), and PPO learned to take it within tens of iterations (RESULTS.md). A
   terminal HALT state with the data's worst return for the rest of the episode (MOReL) also closes the exit, but
   as a lump of up to ``episode_length`` worst steps: on ANYmal a hundred times a whole walking return, which
   swamps the value targets; the time-out keeps the value function's scale.
5. terminate (:func:`terminations`): ``task`` = ``task.terminated(s')``, ``learned`` = the termination head (mean
   logit > 0), ``either``; a rejected step per ``rejected_end`` (step 3).
6. truncate (:func:`truncations`): a time-out (PPO bootstraps it) at ``episode_length`` steps, or at the first step
   with ``u > kappa * u_ref``.

Every ended episode has exactly one cause, in the order of :data:`mopo.imagination.episodes.END_CAUSES`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from envs.tasks.task import Task
from mopo.imagination.config import PredictionKind, RejectedEnd, TerminationKind
from mopo.imagination.starts import data_reward_floor
from worldmodel.base.errors import ConfigError
from worldmodel.data.normalizer import Normalizer
from worldmodel.data.windows import WindowData
from worldmodel.model.network import Prediction


def contacts_from_head(prediction: Prediction) -> Tensor | None:
    """Contact flags (N, C) in {0, 1} (float32) from the contact logits (E, N, C): ``sigmoid(mean over members) >
    0.5``; None for a model without a contact head."""
    if prediction.contact_logits is None:
        return None
    return (prediction.contact_logits.mean(dim=0) > 0.0).to(torch.float32)


def select_state(
    prediction: Prediction, mode: PredictionKind, head: Tensor, per_member: bool, generator: torch.Generator
) -> tuple[Tensor, Tensor | None]:
    """The normalized observed next state (N, D) per ``mode``, and the next member-stream states (E, N, D) (None
    with one stream); ``head`` (N,) int64 is each env's drawn member (step 2 of the module docstring)."""
    mean = prediction.mean
    streams = mean if per_member else None
    if mode == "mean":
        return mean.mean(dim=0), streams
    index = head.view(1, -1, 1).expand(1, -1, mean.shape[-1])
    own = mean.gather(0, index).squeeze(0)
    if mode == "random_head":
        return own, streams
    std = prediction.log_std.gather(0, index).squeeze(0).exp()
    sample = own + std * torch.randn(own.shape, device=own.device, generator=generator)
    return sample, None if streams is None else streams.scatter(0, index, sample.unsqueeze(0))


@dataclass
class GuardedStep:
    """One step's next states after the guard (step 3 of the module docstring).

    Attributes:
        next_state: Raw observed next state, clamped into range. Shape: (N, D).
        fed: Normalized member-stream states, clamped (E, N, D), or None with one stream.
        uncertainty_per_env: u; the penalty's bound where the guard rejected the prediction. Shape: (N,).
        finite: Observed state and u are finite. Shape: (N,) bool.
        in_range: The observed state is inside the data's range. Shape: (N,) bool.
        rejected: The prediction was rejected (not finite, or out of range). Shape: (N,) bool.
    """

    next_state: Tensor
    fed: Tensor | None
    uncertainty_per_env: Tensor
    finite: Tensor
    in_range: Tensor
    rejected: Tensor


class StateGuard:
    """Keeps imagined states finite and inside the data's range (step 3 of the module docstring).

    Args:
        normalizer: The world model's normalizer (its state std widens the range; stream states are normalized).
        state_bounds: Raw per-dim (low, high) (D,) of the training states.
        range_margin: m (``inf`` disables the range check).
        rejected_uncertainty: u of a rejected prediction (the penalty's bound).
        device: Where the bounds live.

    Attributes:
        state_low, state_high: Raw range of an accepted state. Shape: (D,).
    """

    def __init__(
        self,
        normalizer: Normalizer,
        state_bounds: tuple[np.ndarray, np.ndarray],
        range_margin: float,
        rejected_uncertainty: float,
        device: torch.device,
    ) -> None:
        self.normalizer = normalizer
        self.rejected_uncertainty = rejected_uncertainty
        low, high = (torch.as_tensor(b, dtype=torch.float32, device=device) for b in state_bounds)
        width = torch.maximum(high - low, normalizer.state_std) * range_margin
        self.state_low, self.state_high = low - width, high + width
        self._fed_low, self._fed_high = (normalizer.normalize_states(b) for b in (self.state_low, self.state_high))

    def __call__(
        self, state: Tensor, observed: Tensor, fed: Tensor | None, current_fed: Tensor, uncertainty: Tensor
    ) -> GuardedStep:
        """Non-finite -> current state; rejected (non-finite or out of range) -> u at the penalty's bound; clamps
        observed and stream states into the range.

        Args:
            state: Raw current state. Shape: (N, D).
            observed: Normalized observed next state. Shape: (N, D).
            fed: Normalized next member-stream states (E, N, D), or None with one stream.
            current_fed: The streams' current states (E, N, D), kept where the prediction is not finite.
            uncertainty: u of the step. Shape: (N,).
        """
        next_state = self.normalizer.denormalize_states(observed)
        finite = torch.isfinite(next_state).all(dim=-1) & torch.isfinite(uncertainty)
        next_state = torch.where(finite.unsqueeze(-1), next_state, state)
        in_range = ((next_state >= self.state_low) & (next_state <= self.state_high)).all(dim=-1)
        rejected = ~(finite & in_range)
        uncertainty = torch.where(rejected, torch.full_like(uncertainty, self.rejected_uncertainty), uncertainty)
        next_state = torch.clamp(next_state, self.state_low, self.state_high)
        if fed is not None:
            fed = torch.clamp(torch.where(finite.view(1, -1, 1), fed, current_fed), self._fed_low, self._fed_high)
        return GuardedStep(next_state, fed, uncertainty, finite, in_range, rejected)


def rejected_step_floor(rejected_end: RejectedEnd, windows: WindowData) -> float | None:
    """The reward of a rejected step (``rejected_end=time_out``): the data's worst per-step reward over ``windows``'
    segments; None with ``termination``.

    Raises:
        ConfigError: If ``rejected_end=time_out`` and the dataset stores no rewards.
    """
    if rejected_end != "time_out":
        return None
    floor = data_reward_floor(windows.dataset, windows.segment_ids)
    if floor is None:
        raise ConfigError(
            f"{windows.dataset.path}: imagination.rejected_end=time_out charges a rejected step the data's worst "
            "per-step reward, but the dataset stores no rewards; re-collect (or import) it with rewards, or set "
            "imagination.rejected_end=termination"
        )
    return floor


def rejected_reward(raw_reward: Tensor, guarded: GuardedStep, floor: float | None) -> Tensor:
    """The reward (N,) of the step with each rejected prediction's replaced by ``floor``, the data's worst per-step
    reward (``rejected_end=time_out``; None keeps the task's reward of the clamped state)."""
    if floor is None:
        return raw_reward
    return torch.where(guarded.rejected, torch.full_like(raw_reward, floor), raw_reward)


def terminations(
    prediction: Prediction, guarded: GuardedStep, task: Task, termination: TerminationKind, rejected_end: RejectedEnd
) -> tuple[Tensor, Tensor, Tensor]:
    """terminated (N,) bool, the rejected steps that end as time-outs (N,) bool (``rejected_end=time_out``; else
    none), and the exclusive end causes (len(END_CAUSES), N) bool (the time-out rows still False)."""
    no = torch.zeros_like(guarded.finite)
    task_done = task.terminated(guarded.next_state) if termination != "learned" else no
    learned_done = prediction.termination_logit.mean(dim=0) > 0.0 if termination != "task" else no
    nonfinite = ~guarded.finite
    out_of_range = guarded.finite & ~guarded.in_range
    rejected = guarded.rejected
    task_end, learned_end = task_done & ~rejected, learned_done & ~rejected & ~task_done
    rejected_time_outs = rejected if rejected_end == "time_out" else no
    terminated = (rejected & ~rejected_time_outs) | task_end | learned_end
    return terminated, rejected_time_outs, torch.stack([nonfinite, out_of_range, task_end, learned_end, no, no])


def truncations(
    uncertainty: Tensor,
    ended: Tensor,
    causes: Tensor,
    steps: Tensor,
    episode_length: int,
    threshold: float | None,
) -> tuple[Tensor, Tensor]:
    """Time-outs (N,) bool of the envs not ``ended`` yet (by the guard or a termination): u above ``threshold``
    (``kappa * u_ref``; None never), else ``steps`` (N,) since the reset at ``episode_length``; fills their rows of
    ``causes``."""
    over = uncertainty > threshold if threshold is not None else torch.zeros_like(ended)
    uncertain = over & ~ended
    at_length = (steps >= episode_length) & ~ended & ~over
    causes = torch.cat([causes[:4], uncertain.unsqueeze(0), at_length.unsqueeze(0)])
    return uncertain | at_length, causes
