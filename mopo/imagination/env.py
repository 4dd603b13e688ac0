"""``ImaginationEnv``: N imagined rollouts of a world model behind rsl-rl's ``VecEnv`` (paper, Appendix C, MOPO-PPO).

The environment is the world model. Each of the N envs starts from a real ``history``-row span of the dataset
(``mopo/imagination/starts.py``) and is stepped by the policy's actions through :meth:`WorldModel.step`, carrying the
model's own rollout state (``mopo/imagination/rollout_state.py``: E member streams for a ``per_head`` or independent
model, one stream otherwise), so each step's u is the quantity training, validation and calibration measure. The reward
is the task's reward on raw states minus the penalty ``lambda * u / u_ref`` (``mopo/imagination/penalty.py``). Every
operation is one batched tensor operation over all N envs and all E members; nothing on the step path loops in Python.

Starts (at construction, after every per-env reset and in :meth:`ImaginationEnv.reset` with given histories):
the GRU is warmed on the first ``H - 1`` pairs ``(s_0, a_0) .. (s_{H-2}, a_{H-2})`` of the span, the current state
is the last real state ``s_{H-1}``, and the policy's first action is applied by ``model.step`` from there, which
predicts ``s_H``: the rollout's first forecast step, with the data action replaced by the policy's. Only the
resetting envs are encoded (one batched ``encode``) and scattered into the full tensors with ``index_copy``.

One step, for all N envs at once (:meth:`ImaginationEnv.step` runs these as named steps; the rules of 2, 3, 5
and 6 are :mod:`mopo.imagination.step`):

1. predict: actions (non-finite -> 0, clipped to the task's action box) go z-scored into the model with its
   rollout state; the members' Gaussians (E, N, D) come back.
2. select: the state the policy observes, per ``config.prediction`` (``random_head``, ``mean``, ``sample``).
3. guard: a non-finite or out-of-range prediction is rejected: clamped into the data's range, u at the penalty's
   bound, the episode ended (by default as a bootstrapped time-out at the data's worst per-step reward), so PPO
   never sees NaN, Inf or an unbounded reward and never gains by leaving the data.
4. reward: ``task.reward(s, a, s', context, contacts) - penalty(u)`` with the context before the step
   (``mopo/imagination/penalty.py``); contacts are ``sigmoid(mean over members of the contact logits) > 0.5``; then the
   context advances.
5. terminate: per ``config.termination`` (``task``, ``learned``, ``either``), a rejected step per
   ``config.rejected_end``.
6. truncate: a time-out (PPO bootstraps it) at ``config.episode_length`` steps, or at the first step with
   ``u > kappa * u_ref`` (``config.truncate_kappa``).
7. events (``config.events``, off by default; :mod:`mopo.imagination.events`): commands resampled, pushes on the
   observed and fed states, and, in :meth:`ImaginationEnv.get_observations`, observation noise.
8. reset: done envs restart at once. Every ended episode counts under exactly one cause, in the order of
   :data:`~mopo.imagination.episodes.END_CAUSES`.

Task context (``Task.initial_context``): per-env quantities the reward and observation need but the state lacks
(ANYmal: command, previous action, feet air time), drawn from a generator seeded ``seed + CONTEXT_SEED_OFFSET``;
a reset env's context starts from its history (``task.reset_context``). Ant has none (``context=None``).

Checkpoints: :meth:`ImaginationEnv.state_dict` holds everything that moves as the envs run (states, rollout state,
heads, start rows, step counters, episode sums, context, the events' countdowns, the last observation handed out
(with its drawn noise), and the four generators: the starts', the heads', the context's and the events'), as tensors
and plain data; ``mopo train-policy`` stores it in every checkpoint, so that a resumed run's imagined episodes
continue exactly.

Host synchronisation: one device-to-host transfer per step, the indices of the envs that reset.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict
from torch import Tensor

from envs.tasks.task import Task
from mopo.imagination.config import ImaginationConfig, check_compatible
from mopo.imagination.episodes import END_CAUSES, EpisodeBook
from mopo.imagination.events import ImaginationEvents
from mopo.imagination.penalty import UncertaintyPenalty, resolve_penalty
from mopo.imagination.rollout_state import ModelRolloutState
from mopo.imagination.starts import StartSampler, data_state_bounds
from mopo.imagination.step import (
    GuardedStep,
    StateGuard,
    contacts_from_head,
    rejected_reward,
    rejected_step_floor,
    select_state,
    terminations,
    truncations,
)
from worldmodel.base.config import to_dict
from worldmodel.base.io import resolve_device
from worldmodel.data.windows import Batch, WindowData
from worldmodel.model.network import Prediction
from worldmodel.model.uncertainty import UNITS, uncertainty_per_sample
from worldmodel.run.checkpoint import LoadedWorldModel

LOG_PREFIX = "/imagination/"
CONTEXT_SEED_OFFSET = 7919
"""The context's generator is seeded ``seed + CONTEXT_SEED_OFFSET`` so its draws (commands) are a stream apart from
the head draws seeded ``seed``."""


_MOVING = ("state", "head", "start_row", "episode_length_buf")
"""The env's own tensors that change as it steps (:meth:`ImaginationEnv.state_dict`)."""
_EPISODE_BOOK = ("steps", "raw_return", "penalty", "counts", "ended_length_sum")
"""The tensors of :class:`~mopo.imagination.episodes.EpisodeBook` that change as episodes run."""


def _context_tensors(context: Any, task: str) -> dict[str, Tensor] | None:
    """A task context's tensors by field name (copies); None for a task without context."""
    if context is None:
        return None
    if not dataclasses.is_dataclass(context):
        raise TypeError(
            f"task {task}: its context is a {type(context).__name__}, not a dataclass of tensors, so a checkpoint "
            "cannot carry it; make Task.initial_context return a dataclass whose fields are tensors"
        )
    return {field.name: getattr(context, field.name).clone() for field in dataclasses.fields(context)}


def _restored(current: Tensor, saved: Tensor, name: str) -> Tensor:
    """``saved`` on ``current``'s device and dtype, after checking it has ``current``'s shape."""
    if saved.shape != current.shape:
        raise ValueError(
            f"ImaginationEnv.load_state_dict: the saved {name} has shape {tuple(saved.shape)}, this env's is "
            f"{tuple(current.shape)}; restore a state of an env with the same config, model and task"
        )
    return saved.to(current.device, current.dtype).clone()


class ImaginationEnv(VecEnv):
    """N imagined rollouts of a world model, with MOPO's uncertainty-penalized reward (module docstring).

    Args:
        config: The imagined environment.
        world_model: A loaded world model (model, normalizer, dataset metadata); the model is moved to the device.
        task: The task whose reward, termination and policy observation are used; must match the model's data.
        windows: Windows of the split whose segments give the start histories (their dataset and normalizer).
        state_bounds: Raw per-dim (low, high) (D,) of the training states for the range check; None computes
            them from ``windows``' segments (pass the train split's when starting from validation segments).
        penalty: The penalty, resolved on the training split (:func:`~mopo.imagination.penalty.resolve_penalty`); None
        resolves
            it on ``windows``, which must then be the training split.

    Attributes:
        state: Raw observed state of every env. Shape: (N, D).
        rollout: The model's own rollout state (hidden state, member streams).
        penalty: The uncertainty penalty (lambda, u_ref, kappa).
        context: The task context of the N envs (None for Ant), on the device.
        head: Member drawn for each env's episode (``random_head`` / ``sample``). Shape: (N,) int64.
        start_row: Dataset row of the first history row of each env's episode. Shape: (N,) int64.
        episode_length_buf: Steps since each env's reset (rsl-rl may randomize it). Shape: (N,) int64.

    Raises:
        ConfigError: On a task / model mismatch, a learned termination without a termination head, a task with
            contact flags and a model without a contact head of that width, a split without a span of
            ``history`` rows, or a normalized penalty without a reference uncertainty.
    """

    def __init__(
        self,
        config: ImaginationConfig,
        world_model: LoadedWorldModel,
        task: Task,
        windows: WindowData,
        state_bounds: tuple[np.ndarray, np.ndarray] | None = None,
        penalty: UncertaintyPenalty | None = None,
    ) -> None:
        check_compatible(config, world_model, task)
        self.config, self.task, self.world_model, self.windows = config, task, world_model, windows
        self.device = resolve_device(config.device)
        self.model = world_model.model.to(self.device).eval()
        self.normalizer = world_model.normalizer.to(self.device)
        self.num_envs, self.num_actions = config.num_envs, task.action_dim
        self.max_episode_length = config.episode_length
        self.num_members = self.model.num_members
        if penalty is None:
            penalty = resolve_penalty(config, world_model, windows)
        self.penalty: UncertaintyPenalty = penalty
        bound = self.penalty.max_uncertainty
        rejected_uncertainty = bound if math.isfinite(bound) else 0.0

        self.action_low, self.action_high = task.action_bounds(self.device)
        if state_bounds is None:
            state_bounds = data_state_bounds(windows.dataset, windows.segment_ids)
        margin = config.range_margin
        self.state_guard = StateGuard(self.normalizer, state_bounds, margin, rejected_uncertainty, self.device)
        self.state_low, self.state_high = self.state_guard.state_low, self.state_guard.state_high
        self.reward_floor = rejected_step_floor(config.rejected_end, windows)
        self._end_rules = (config.termination, config.rejected_end)

        self.starts = StartSampler(windows, config.history, config.seed)
        self._generator = torch.Generator(device=self.device).manual_seed(config.seed)
        self._context_generator = torch.Generator(device=self.device).manual_seed(config.seed + CONTEXT_SEED_OFFSET)
        self.rollout = ModelRolloutState(self.model, self.num_envs, self.device, config.compile_step)
        self.events = ImaginationEvents(config.events, task, self.num_envs, self.normalizer, self.device, config.seed)
        self._observation: Tensor | None = None  # the last one handed out (a checkpoint carries it)
        self._pending_observation: Tensor | None = None  # a restored one, for the next get_observations()
        self.cfg = self.describe()

        n = self.num_envs
        self.state = torch.zeros(n, task.state_dim, device=self.device)
        self.head = torch.zeros(n, dtype=torch.long, device=self.device)
        self.start_row = torch.zeros(n, dtype=torch.long, device=self.device)
        self.episode_length_buf = torch.zeros(n, dtype=torch.long, device=self.device)
        self.episodes = EpisodeBook(n, self.device)
        self.context = task.initial_context(n, self.device, self._context_generator)
        self.reset()

    @property
    def hidden(self) -> Tensor:
        """The GRU hidden state (``ModelRolloutState.hidden``): (layers, N, H) one stream, (layers, E x N, H)
        shared member streams, (E, layers, N, H) independent."""
        return self.rollout.hidden

    # ------------------------------------------------------------------------------------------------------
    # rsl-rl VecEnv
    # ------------------------------------------------------------------------------------------------------

    def get_observations(self) -> TensorDict:
        """``{"policy": task.policy_observation(state, context=context)}``, (N, O), with the training events'
        observation noise when it is on (a fresh draw per call). Right after :meth:`load_state_dict`, and before any
        step or reset, it is the observation the saved env last handed out, noise included, with nothing drawn: what
        a resumed rsl-rl runner asks for first is what the uninterrupted one was about to act on."""
        if self._pending_observation is not None:
            observation, self._pending_observation = self._pending_observation, None
        else:
            observation = self.events.observe(self.task.policy_observation(self.state, context=self.context))
        self._observation = observation
        return TensorDict({"policy": observation}, batch_size=[self.num_envs])

    @torch.no_grad()
    def step(self, actions: Tensor) -> tuple[TensorDict, Tensor, Tensor, dict[str, Any]]:
        """Steps all N imagined envs once and resets those that are done (module docstring).

        Args:
            actions: Policy actions. Shape: (N, A).

        Returns:
            observations ``{"policy": (N, O)}`` (after resets); rewards (N,) float32 = raw reward - penalty;
            dones (N,) int64 (terminated or timed out); extras:

            - ``time_outs`` (N,) bool: timed out (episode length, uncertainty, or a rejected step with
              ``rejected_end=time_out``) and not terminated (PPO bootstraps);
            - ``terminated`` (N,) bool; ``rejected`` (N,) bool: the guard rejected the prediction (the episode ended,
              as a time-out or a termination per ``rejected_end``); ``end_cause`` (N,) int64: index into
              :data:`END_CAUSES`, -1 = not ended;
            - ``raw_reward``, ``penalty`` (N,): task reward, penalty(u);
            - ``uncertainty_per_env`` (N,): u of this step (units: ``describe()["penalty"]["units"]``);
              ``uncertainty`` is the same tensor (the name ``mopo/imagination/gym_adapter.py`` and
              ``mopo/evaluation/backends.py`` read);
            - ``action`` (N, A) the clipped action, ``next_state`` (N, D) the raw observed next state before any
              reset; ``final_observation`` (N, O) the policy's observation of ``next_state`` with the context
              before any reset (the terminal observation of the envs that ended); ``contacts`` (N, C) the contact
              head's flags (only for a model with one);
            - ``log``: :meth:`_log`'s batch means and counts, and ``episode_length``, ``episode_raw_return``,
              ``episode_penalty`` (tensors) of the episodes that ended at this step.

        Raises:
            ValueError: If ``actions`` is not (N, A).
        """
        self._pending_observation = None
        state, action = self.state, self._clip(actions)
        prediction, hidden = self._predict(state, action)
        guarded = self._guard(state, prediction)
        contacts = contacts_from_head(prediction)
        raw_reward, penalty = self._reward(state, action, guarded, contacts)
        terminated, rejected_time_outs, causes = terminations(prediction, guarded, self.task, *self._end_rules)
        time_outs, causes = self._truncate(guarded.uncertainty_per_env, terminated, rejected_time_outs, causes)
        self.state, fed = guarded.next_state, guarded.fed
        if self.events.active:
            self.state, fed = self.events.step(self.state, fed, self.context)
        self.rollout.commit(hidden, fed)
        step_counts = self.episodes.add_step(raw_reward, penalty, causes)
        dones = terminated | time_outs
        log = self._log(raw_reward, penalty, guarded.uncertainty_per_env, step_counts, time_outs)
        extras = self._extras(action, guarded, contacts, raw_reward, penalty, terminated, time_outs, causes, log)
        log.update(self._reset_done(dones))  # after the extras took the ended envs' terminal observations
        return self.get_observations(), raw_reward - penalty, dones.long(), extras

    # ------------------------------------------------------------------------------------------------------
    # the named steps
    # ------------------------------------------------------------------------------------------------------

    def _clip(self, actions: Tensor) -> Tensor:
        """The policy's actions (N, A) on the device, non-finite -> 0, clipped to the task's action box.

        Raises:
            ValueError: If ``actions`` is not (N, A).
        """
        if tuple(actions.shape) != (self.num_envs, self.num_actions):
            raise ValueError(
                f"ImaginationEnv.step: actions must have shape ({self.num_envs}, {self.num_actions}), "
                f"got {tuple(actions.shape)}"
            )
        action = torch.nan_to_num(actions.to(self.device, torch.float32), nan=0.0)
        return torch.clamp(action, self.action_low, self.action_high)

    def _predict(self, state: Tensor, action: Tensor) -> tuple[Prediction, Tensor]:
        """Members (E, N, D) of the next state and the new hidden state, from the model's rollout state."""
        observed = None if self.rollout.per_member else self.normalizer.normalize_states(state)
        return self.rollout.predict(observed, self.normalizer.normalize_actions(action))

    def _guard(self, state: Tensor, prediction: Prediction) -> GuardedStep:
        """The observed next state per ``config.prediction`` and its u, through the guard (steps 2 and 3)."""
        mode, per_member = self.config.prediction, self.rollout.per_member
        observed, fed = select_state(prediction, mode, self.head, per_member, self._generator)
        uncertainty = uncertainty_per_sample(prediction, self.config.uncertainty, self.model.uncertainty_dims)
        return self.state_guard(state, observed, fed, self.rollout.fed, uncertainty)

    def _reward(
        self, state: Tensor, action: Tensor, guarded: GuardedStep, contacts: Tensor | None
    ) -> tuple[Tensor, Tensor]:
        """Task reward (N,) with the context before the step (then advanced) and the penalty (N,)."""
        raw_reward, _ = self.task.reward(state, action, guarded.next_state, context=self.context, contacts=contacts)
        raw_reward = torch.nan_to_num(raw_reward, nan=0.0, posinf=0.0, neginf=0.0)
        raw_reward = rejected_reward(raw_reward, guarded, self.reward_floor)
        self.task.advance_context(self.context, action, contacts, self._context_generator)
        return raw_reward, self.penalty(guarded.uncertainty_per_env)

    def _truncate(
        self, uncertainty: Tensor, terminated: Tensor, rejected_time_outs: Tensor, causes: Tensor
    ) -> tuple[Tensor, Tensor]:
        """Counts the step and returns every time-out (N,) bool: the rejected steps that end as time-outs and the
        uncertainty and length time-outs of the envs not ended otherwise; and the causes, rows filled (step 6)."""
        self.episode_length_buf = self.episode_length_buf + 1
        threshold, length = self.penalty.truncation_threshold, self.config.episode_length
        ended = terminated | rejected_time_outs
        time_outs, causes = truncations(uncertainty, ended, causes, self.episode_length_buf, length, threshold)
        return time_outs | rejected_time_outs, causes

    def _extras(
        self,
        action: Tensor,
        guarded: GuardedStep,
        contacts: Tensor | None,
        raw_reward: Tensor,
        penalty: Tensor,
        terminated: Tensor,
        time_outs: Tensor,
        causes: Tensor,
        log: dict[str, Tensor],
    ) -> dict[str, Any]:
        """The step's ``extras`` (:meth:`step`); call before the resets (``final_observation`` uses the context)."""
        extras = {
            "time_outs": time_outs,
            "terminated": terminated,
            "rejected": guarded.rejected,
            "end_cause": torch.where(causes.any(dim=0), causes.float().argmax(dim=0), -1),
            "raw_reward": raw_reward,
            "penalty": penalty,
            "uncertainty_per_env": guarded.uncertainty_per_env,
            "uncertainty": guarded.uncertainty_per_env,
            "action": action,
            "next_state": guarded.next_state,
            "final_observation": self.task.policy_observation(guarded.next_state, context=self.context),
            "log": log,
        }
        if contacts is not None:
            extras["contacts"] = contacts
        return extras

    def _log(
        self, raw_reward: Tensor, penalty: Tensor, uncertainty: Tensor, step_counts: Tensor, time_outs: Tensor
    ) -> dict[str, Tensor]:
        """``/imagination/`` batch means of the step (``raw_reward``, ``penalty``, ``reward``,
        ``batch_mean_uncertainty_<estimator>``, ``batch_mean_uncertainty_over_u_ref``) and counts: the ended
        episodes by cause (:data:`END_CAUSES`), ``time_outs`` (every kind) and ``penalty_clipped`` (accepted envs
        whose u exceeded the penalty's bound)."""
        log = {
            f"{LOG_PREFIX}raw_reward": raw_reward.mean(),
            f"{LOG_PREFIX}penalty": penalty.mean(),
            f"{LOG_PREFIX}reward": (raw_reward - penalty).mean(),
            f"{LOG_PREFIX}batch_mean_uncertainty_{self.config.uncertainty}": uncertainty.mean(),
            f"{LOG_PREFIX}time_outs": time_outs.sum().float(),
            f"{LOG_PREFIX}penalty_clipped": self.penalty.clipped(uncertainty).sum().float(),
        }
        relative = self.penalty.relative(uncertainty)
        if relative is not None:
            log[f"{LOG_PREFIX}batch_mean_uncertainty_over_u_ref"] = relative.mean()
        for name, count in zip(END_CAUSES, step_counts, strict=True):
            log[f"{LOG_PREFIX}{name}"] = count.float()
        return log

    # ------------------------------------------------------------------------------------------------------
    # resets
    # ------------------------------------------------------------------------------------------------------

    @torch.no_grad()
    def reset(self, env_ids: Tensor | None = None, histories: Batch | None = None) -> None:
        """Starts new episodes from real histories, with the GRU warmed on them (module docstring).

        Args:
            env_ids: Envs to reset (K,) int64; None resets all N.
            histories: Normalized spans to start from, ``states`` (K, history, D) and ``actions``
                (K, history, A) (e.g. ``WindowData.rows(starts, history)``, whose ``index`` holds the start rows);
                None draws spans uniformly from the start rows of the split.

        Raises:
            ValueError: If ``histories`` does not match ``env_ids`` and ``config.history``.
        """
        self._pending_observation = None
        if env_ids is None:
            env_ids = torch.arange(self.num_envs, device=self.device)
        env_ids = env_ids.to(self.device, torch.long).reshape(-1)
        if histories is not None:
            self.starts.check(histories, env_ids.numel(), self.task.state_dim, self.task.action_dim)
        if env_ids.numel():
            self._reset_envs(env_ids, histories)

    def reseed(self, seed: int) -> None:
        """Reseeds the span draws, the head draws / samples and the context's draws (e.g. before a reset, for
        reproducible episodes)."""
        self.starts.reseed(seed)
        self._generator.manual_seed(seed)
        self._context_generator.manual_seed(seed + CONTEXT_SEED_OFFSET)

    # ------------------------------------------------------------------------------------------------------
    # checkpoints
    # ------------------------------------------------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        """Everything that moves while the N envs run, as tensors (copies) and plain data, so that a run restored
        with :meth:`load_state_dict` steps on exactly as this one would: the states, the model's rollout state, the
        drawn heads, start rows and step counters, the episodes' running sums and counts, the task context, the
        training events' countdowns and generator (:meth:`~mopo.imagination.events.ImaginationEvents.state_dict`),
        the last observation handed out (its noise is drawn, so it is not recomputed; None before the first), and
        the three generators (the NumPy start draws' as its bit generator's plain ``state`` dict; the heads' and
        the context's torch generators as byte tensors). rsl-rl and ``torch.save`` take it as it is, and
        :func:`~worldmodel.base.safe_load.load_weights_only` reads it back.

        Raises:
            TypeError: If the task's context is neither None nor a dataclass of tensors.
        """
        return {
            **{name: getattr(self, name).clone() for name in _MOVING},
            "rollout": {"hidden": self.rollout.hidden.clone(), "fed": self.rollout.fed.clone()},
            "episodes": {name: getattr(self.episodes, name).clone() for name in _EPISODE_BOOK},
            "context": _context_tensors(self.context, self.task.name),
            "events": self.events.state_dict(),
            "observation": None if self._observation is None else self._observation.clone(),
            "generators": {
                "starts": self.starts.generator_state(),
                "heads": self._generator.get_state(),
                "context": self._context_generator.get_state(),
            },
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continues from a :meth:`state_dict` of an env of the same config, model and task (its tensors may be
        on another device).

        Raises:
            ValueError: If a saved tensor's shape is not this env's (the entry and both shapes named).
        """
        for name in _MOVING:
            setattr(self, name, _restored(getattr(self, name), state[name], name))
        for name in ("hidden", "fed"):
            setattr(self.rollout, name, _restored(getattr(self.rollout, name), state["rollout"][name], name))
        for name in _EPISODE_BOOK:
            setattr(self.episodes, name, _restored(getattr(self.episodes, name), state["episodes"][name], name))
        for name, value in (state["context"] or {}).items():
            setattr(self.context, name, _restored(getattr(self.context, name), value, f"context.{name}"))
        self.events.load_state_dict(state["events"])
        observation = state["observation"]
        if observation is not None:
            shape = (self.num_envs, self.task.observation_dim)
            self._pending_observation = _restored(torch.empty(shape, device=self.device), observation, "observation")
            self._observation = self._pending_observation
        generators = state["generators"]
        self.starts.set_generator_state(generators["starts"])
        self._generator.set_state(generators["heads"].cpu())
        self._context_generator.set_state(generators["context"].cpu())

    def sample_histories(self, count: int) -> Batch:
        """``count`` spans of ``history`` rows drawn uniformly from the start rows (normalized, on the device)."""
        return self.starts.sample(count)

    def _reset_done(self, dones: Tensor) -> dict[str, Tensor]:
        """Closes the episodes of the done envs (N,) bool and restarts those envs; returns the ended episodes' log
        entries (``/imagination/episode_length`` ...)."""
        ids = dones.nonzero().squeeze(-1)  # the step's one device-to-host synchronisation
        ended = {f"{LOG_PREFIX}{name}": value for name, value in self.episodes.end(ids).items()}
        if ids.numel():
            self._reset_envs(ids, None)
        return ended

    def _reset_envs(self, env_ids: Tensor, histories: Batch | None) -> None:
        """Warms the model on the K histories and scatters rollout state, state, head and counters into env_ids
        (K,); resets their context from the histories (``task.reset_context``)."""
        if histories is None:
            histories = self.sample_histories(env_ids.numel())
        states = histories.states.to(self.device)
        actions = histories.actions.to(self.device)
        self.rollout.restart(env_ids, states, actions)
        self.state = self.state.index_copy(0, env_ids, self.normalizer.denormalize_states(states[:, -1]))
        heads = torch.randint(self.num_members, (env_ids.numel(),), device=self.device, generator=self._generator)
        self.head = self.head.index_copy(0, env_ids, heads)
        self.start_row = self.start_row.index_copy(0, env_ids, histories.index.to(self.device, torch.long))
        self.episode_length_buf = self.episode_length_buf.index_fill(0, env_ids, 0)
        self.episodes.restart(env_ids)
        self.events.restart(env_ids)
        contacts = None if histories.contacts is None else histories.contacts.to(self.device)
        history_actions = self.normalizer.denormalize_actions(actions)
        self.task.reset_context(self.context, env_ids, self._context_generator, history_actions, contacts)

    # ------------------------------------------------------------------------------------------------------
    # summaries
    # ------------------------------------------------------------------------------------------------------

    def termination_counts(self) -> dict[str, int]:
        """Episodes ended since construction by cause (:data:`END_CAUSES`; each episode counts once)."""
        return self.episodes.termination_counts()

    def episode_summary(self) -> dict[str, Any]:
        """Episodes ended since construction: ``episodes``, ``episode_length_mean`` and the counts by cause."""
        return self.episodes.summary()

    def describe(self) -> dict[str, Any]:
        """Everything that defines this imagined environment, for every artifact made with it (plain data)."""
        model = self.model
        return {
            "imagination": to_dict(self.config),
            "penalty_lambda": self.config.penalty_lambda,
            "uncertainty": self.config.uncertainty,
            "uncertainty_units": UNITS[self.config.uncertainty],
            "penalty": self.penalty.describe(),
            "rejected_step": {"end": self.config.rejected_end, "reward": self.reward_floor},
            "rollout_state": self.rollout.kind,
            "end_causes": list(END_CAUSES),
            "task": self.task.name,
            "world_model": {
                "path": str(self.world_model.path),
                "model_config": to_dict(model.config),
                "num_members": self.num_members,
                "has_termination": model.has_termination,
            },
            "device": str(self.device),
            "action_range": [self.action_low.tolist(), self.action_high.tolist()],
            "num_start_rows": int(self.starts.rows.size),
            "start_segments": len(self.windows.segment_ids),
        }
