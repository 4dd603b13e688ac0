"""``ImaginationEnv``: N imagined rollouts of a world model behind rsl-rl's ``VecEnv`` (paper, Appendix C, MOPO-PPO).

The environment is the world model. Each of the N envs starts from a real ``history``-row span of the dataset
and is stepped by the policy's actions through :meth:`WorldModel.step`; the reward is the task's own reward on
raw (de-normalized) states minus an uncertainty penalty ``lambda * u`` (MOPO, Yu et al. 2020; RWM-U, Li et al.
2025). Every operation of a step is one batched tensor operation over all N envs and all E members; nothing on
the step path loops over envs or heads in Python.

Start states and resets (one convention, used at construction, after every per-env reset and by
:meth:`ImaginationEnv.reset` with given histories). A start is a real span of ``H = config.history`` rows
``(s_0, a_0) .. (s_{H-1}, a_{H-1})`` inside one segment of the start split:

- the GRU is warmed on the first ``H - 1`` pairs, ``(s_0, a_0) .. (s_{H-2}, a_{H-2})`` (:meth:`WorldModel.encode`);
- the env's current state is the last real state ``s_{H-1}`` (raw); its data action is not used;
- the policy's first action ``a`` is applied by ``model.step(hidden, s_{H-1}, a)``, which predicts ``s_H``.

This is exactly the computation the model was trained with (encoding all H pairs and predicting ``s_H`` is the
same GRU recurrence), with the data action ``a_{H-1}`` replaced by the policy's. A resetting env never starts from
a zero hidden state: only the resetting envs' histories are encoded (one batched ``encode``) and their hidden
states, current states and drawn heads are scattered into the full tensors with ``index_copy``. Spans whose last
row is a terminal state are never drawn.

One step, for all N envs at once:

1. actions: non-finite entries become 0, then clipped to the task's action box (Ant: [-1, 1]); the clipped action
   is what the model, the reward's control cost and ``extras["action"]`` see. The model gets it z-scored.
2. prediction: the E members' Gaussians for the next state (normalized). The next state is, per
   ``config.prediction``: ``random_head`` the mean of one member drawn per episode (redrawn at reset);
   ``mean`` the ensemble mean; ``sample`` a sample of the drawn member's Gaussian.
3. uncertainty ``u`` (N,) of this step's prediction: ``disagreement`` = :func:`worldmodel.uncertainty.epistemic`
   (variance over members of the normalized means, mean over D; the paper's estimator) or ``max_std`` =
   :func:`worldmodel.uncertainty.max_predicted_std` (MOPO's max over members of the predicted std's norm).
4. safety: a next state with a non-finite entry (or a non-finite ``u``) is replaced by the current state and its
   ``u`` by 0, and the env terminates (``nonfinite``). A finite state outside the data's range (per dim
   ``[min - m w, max + m w]`` of the training states, ``w = max(max - min, std)``, ``m = config.range_margin``)
   terminates (``out_of_range``). The reward and the terminal observation use the state clamped into that range,
   so PPO never sees NaN, Inf or an unbounded reward; in-range states are unchanged by the clamp.
5. contacts (tasks with contact flags, ANYmal): the model's contact head, ``sigmoid(mean over members of the
   logits) > 0.5`` as {0, 1} floats (N, C) (``extras["contacts"]``).
   reward ``r = task.reward(s, a, s', context=context, contacts=contacts) - lambda * u`` on raw states, with the
   task context *before* the step; ``extras["raw_reward"]`` is the task reward. Then the context moves on
   (``task.advance_context(context, a, contacts)``: previous action, feet air time, command resampling).
6. termination per ``config.termination``: ``task`` = ``task.terminated(s')``; ``learned`` = the model's
   termination head, ``sigmoid(mean over members of the logit) > 0.5``; ``either`` = their OR. Out-of-range and
   non-finite states always terminate. Time-out: ``episode_length_buf`` reaches ``config.horizon`` without a
   termination (``extras["time_outs"]``, so PPO bootstraps it). Envs that are done are reset at once.

Task context (``Task.initial_context``): per-env quantities that the reward and the observation need but the state
lacks (ANYmal: the velocity command, the previous action, the feet air time). The env holds one context for its N
envs on its device, drawn from its own generator (seeded ``seed + CONTEXT_SEED_OFFSET``, a stream apart from the
head draws). Commands are not in the dataset: each episode draws fresh ones and the context resamples them (ANYmal:
every 10 s). A reset env's context starts from its history: ``task.reset_context`` gets the history's actions and
contact flags (ANYmal takes the data action of the second-to-last row as the previous action and counts the feet
air time over the contact flags).
Tasks without a context (Ant) get ``context=None`` everywhere.

Host synchronisation: a step has one device-to-host transfer, the indices of the envs that reset (their
histories are gathered from the dataset on the host); episode statistics reuse those indices.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Literal, get_args, get_type_hints

import numpy as np
import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict
from torch import Tensor

from envs.task import Task, make_task
from worldmodel.checkpoint import LoadedWorldModel
from worldmodel.config import ConfigError, from_dict, to_dict
from worldmodel.data import Batch, DataConfig, WindowData, load_splits
from worldmodel.dataset import TrajectoryDataset
from worldmodel.io import resolve_device
from worldmodel.uncertainty import epistemic, max_predicted_std

UncertaintyKind = Literal["disagreement", "max_std"]
PredictionKind = Literal["random_head", "mean", "sample"]
TerminationKind = Literal["task", "learned", "either"]
StartSplit = Literal["train", "val"]

LOG_PREFIX = "/imagination/"
CONTEXT_SEED_OFFSET = 7919
"""The context's generator is seeded ``seed + CONTEXT_SEED_OFFSET`` so its draws (commands) are a stream apart from
the head draws seeded ``seed``."""


@dataclass
class ImaginationConfig:
    """The imagined environment (``imagination.*`` in the MOPO-PPO configs)."""

    num_envs: int = 4096
    """N, imagined rollouts stepped in parallel on one device."""
    horizon: int = 160
    """Time-out of an imagined episode, in steps (``max_episode_length``)."""
    history: int = 32
    """Rows of the real start span: the GRU is warmed on the first ``history - 1`` (state, action) pairs and the
    last state is the env's current state (module docstring). At least 2."""
    penalty_lambda: float = 1.0
    """lambda of the penalized reward ``r - lambda * u`` (>= 0; 0 = no penalty)."""
    uncertainty: UncertaintyKind = "disagreement"
    """``disagreement``: the paper's epistemic variance of the members' means; ``max_std``: MOPO's max over
    members of the norm of the predicted std."""
    prediction: PredictionKind = "random_head"
    """Next state: the mean of ``random_head`` (one member drawn per episode); the ensemble ``mean``; a ``sample``
    of the drawn member's Gaussian."""
    termination: TerminationKind = "task"
    """``task``: the task's termination of the predicted state; ``learned``: the model's termination head
    (needs a model trained with one); ``either``: their OR."""
    range_margin: float = 0.5
    """m: a state dim leaves the data's range outside ``[min - m w, max + m w]``, ``w = max(max - min, std)`` of the
    training states (>= 0; ``inf`` disables the check)."""
    start_split: StartSplit = "train"
    """Split whose segments give the start histories (used by :func:`make_imagination_env`)."""
    seed: int = 0
    """Seeds the start-span draws (NumPy) and the head draws and samples (torch, on the device)."""
    device: str = "auto"
    """``auto`` (CUDA when present), ``cpu`` or ``cuda[:i]``; the world model is moved there."""

    def __post_init__(self) -> None:
        hints = get_type_hints(type(self))
        for f in dataclasses.fields(self):
            allowed = get_args(hints[f.name])
            if getattr(hints[f.name], "__origin__", None) is Literal and getattr(self, f.name) not in allowed:
                raise ConfigError(
                    f"imagination.{f.name}: expected one of {allowed}, got {getattr(self, f.name)!r}; fix the config"
                )
        checks = [
            (self.num_envs >= 1, f"num_envs must be >= 1, got {self.num_envs}"),
            (self.horizon >= 1, f"horizon must be >= 1, got {self.horizon}"),
            (self.history >= 2, f"history must be >= 2 (at least one warm-up pair), got {self.history}"),
            (
                math.isfinite(self.penalty_lambda) and self.penalty_lambda >= 0,
                f"penalty_lambda must be finite and >= 0, got {self.penalty_lambda}",
            ),
            (self.range_margin >= 0, f"range_margin must be >= 0 (inf disables), got {self.range_margin}"),
        ]
        for ok, message in checks:
            if not ok:
                raise ConfigError(f"imagination.{message}")


def data_state_bounds(
    dataset: TrajectoryDataset, segment_ids: np.ndarray, chunk_rows: int = 262144
) -> tuple[np.ndarray, np.ndarray]:
    """Per-dim min and max of the raw states of ``segment_ids`` (streamed in chunks).

    Returns:
        (low, high), each (D,) float64.
    """
    low = np.full(dataset.meta.state_dim, np.inf)
    high = np.full(dataset.meta.state_dim, -np.inf)
    for segment in np.asarray(segment_ids, dtype=np.int64):
        begin, length = int(dataset.segment_starts[segment]), int(dataset.segment_lengths[segment])
        for start in range(begin, begin + length, chunk_rows):
            rows = np.asarray(dataset.states[start : min(start + chunk_rows, begin + length)])
            low = np.minimum(low, rows.min(axis=0))
            high = np.maximum(high, rows.max(axis=0))
    return low, high


def start_rows(dataset: TrajectoryDataset, segment_ids: np.ndarray, history: int) -> np.ndarray:
    """Every global row r such that rows ``r .. r + history - 1`` lie in one of ``segment_ids`` and row
    ``r + history - 1`` is not a terminal state. Returns (K,) int64 (possibly empty)."""
    ids = np.asarray(segment_ids, dtype=np.int64)
    lengths = dataset.segment_lengths[ids].astype(np.int64)
    ends = dataset.segment_starts[ids] + lengths
    if dataset.terminated is not None:
        lengths = lengths - np.asarray(dataset.terminated[ends - 1], dtype=np.int64)
    counts = np.maximum(lengths - history + 1, 0)
    first = np.repeat(dataset.segment_starts[ids].astype(np.int64), counts)
    offsets = np.arange(int(counts.sum()), dtype=np.int64) - np.repeat(np.cumsum(counts) - counts, counts)
    return first + offsets


def contacts_from_head(prediction: Any) -> Tensor | None:
    """Contact flags (N, C) in {0, 1} (float32) from the contact logits (E, N, C): ``sigmoid(mean over members) >
    0.5``; None for a model without a contact head."""
    if prediction.contact_logits is None:
        return None
    return (prediction.contact_logits.mean(dim=0) > 0.0).to(torch.float32)


class ImaginationEnv(VecEnv):
    """N imagined rollouts of a world model, with MOPO's uncertainty-penalized reward (module docstring).

    Args:
        config: The imagined environment.
        world_model: A loaded world model (model, normalizer, dataset metadata); the model is moved to the device.
        task: The task whose reward, termination and policy observation are used; must match the model's data.
        windows: Windows of the split whose segments give the start histories (their dataset and normalizer).
        state_bounds: Raw per-dim (low, high) (D,) of the training states for the range check; None computes
            them from ``windows``' segments (pass the train split's when starting from validation segments).

    Attributes:
        state: Raw current state of every env. Shape: (N, D).
        context: The task context of the N envs (commands, previous action, ...; None for Ant), on the device.
        hidden: GRU hidden state, (layers, N, H) shared or (E, layers, N, H) independent backbone.
        head: Member drawn for each env's episode (``random_head`` / ``sample``). Shape: (N,) int64.
        start_row: Dataset row of the first history row of each env's episode. Shape: (N,) int64.
        episode_length_buf: Steps since each env's reset (rsl-rl may randomize it). Shape: (N,) int64.

    Raises:
        ConfigError: On a task / model mismatch, a learned termination without a termination head, a task with
            contact flags and a model without a contact head of that width, or a split without a span of
            ``history`` rows.
    """

    def __init__(
        self,
        config: ImaginationConfig,
        world_model: LoadedWorldModel,
        task: Task,
        windows: WindowData,
        state_bounds: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        model, meta = world_model.model, world_model.meta
        if (meta.task, meta.state_dim, meta.action_dim) != (task.name, task.state_dim, task.action_dim):
            raise ConfigError(
                f"imagination: the world model was trained on task {meta.task!r} (D={meta.state_dim}, "
                f"A={meta.action_dim}) but the task is {task.name!r} (D={task.state_dim}, A={task.action_dim}); "
                "use a world model of this task"
            )
        if config.termination != "task" and not model.has_termination:
            raise ConfigError(
                f"imagination.termination={config.termination!r} needs a world model with a termination head "
                f"({world_model.path} has none); use termination=task"
            )
        if task.contact_dim > 0 and model.contact_dim != task.contact_dim:
            raise ConfigError(
                f"imagination: task {task.name!r} computes its reward from {task.contact_dim} contact flags but the "
                f"world model {world_model.path} has a contact head of {model.contact_dim}; train it on a dataset "
                "with contacts (the contact head is built from the dataset metadata)"
            )
        self.config = config
        self.task = task
        self.world_model = world_model
        self.windows = windows
        self.device = resolve_device(config.device)
        self.model = model.to(self.device).eval()
        self.normalizer = world_model.normalizer.to(self.device)
        self.num_envs = config.num_envs
        self.num_actions = task.action_dim
        self.max_episode_length = config.horizon
        self.num_members = model.num_members

        self.action_low, self.action_high = task.action_bounds(self.device)
        if state_bounds is None:
            state_bounds = data_state_bounds(windows.dataset, windows.segment_ids)
        low, high = (torch.as_tensor(b, dtype=torch.float32, device=self.device) for b in state_bounds)
        width = torch.maximum(high - low, self.normalizer.state_std) * config.range_margin
        self.state_low, self.state_high = low - width, high + width

        self._start_rows = start_rows(windows.dataset, windows.segment_ids, config.history)
        if self._start_rows.size == 0:
            raise ConfigError(
                f"imagination: no segment of the start split has {config.history} rows (non-terminal last row); "
                "lower imagination.history or use a dataset with longer segments"
            )
        self._rng = np.random.default_rng(config.seed)
        self._generator = torch.Generator(device=self.device).manual_seed(config.seed)
        self._context_generator = torch.Generator(device=self.device).manual_seed(config.seed + CONTEXT_SEED_OFFSET)
        self._batch_dim = 1 if model.config.backbone == "shared" else 2
        self.cfg = self.describe()

        n = self.num_envs
        self.state = torch.zeros(n, task.state_dim, device=self.device)
        self.hidden = model.initial_hidden(n, self.device)
        self.head = torch.zeros(n, dtype=torch.long, device=self.device)
        self.start_row = torch.zeros(n, dtype=torch.long, device=self.device)
        self.episode_length_buf = torch.zeros(n, dtype=torch.long, device=self.device)
        self._episode_steps = torch.zeros(n, dtype=torch.long, device=self.device)
        self._episode_raw_return = torch.zeros(n, device=self.device)
        self._episode_penalty = torch.zeros(n, device=self.device)
        self._counts = torch.zeros(len(_TERMINATION_REASONS), dtype=torch.long, device=self.device)
        self.context = task.initial_context(n, self.device, self._context_generator)
        self.reset()

    # ------------------------------------------------------------------------------------------------------
    # rsl-rl VecEnv
    # ------------------------------------------------------------------------------------------------------

    def get_observations(self) -> TensorDict:
        """``{"policy": task.policy_observation(state, context=context)}``, (N, O)."""
        observation = self.task.policy_observation(self.state, context=self.context)
        return TensorDict({"policy": observation}, batch_size=[self.num_envs])

    @torch.no_grad()
    def step(self, actions: Tensor) -> tuple[TensorDict, Tensor, Tensor, dict[str, Any]]:
        """Steps all N imagined envs once and resets those that are done (module docstring).

        Args:
            actions: Policy actions. Shape: (N, A).

        Returns:
            observations ``{"policy": (N, O)}`` (after resets); rewards (N,) float32 = raw reward - lambda * u;
            dones (N,) int64 (terminated or timed out, as rsl-rl's and Isaac Lab's envs return them); extras:

            - ``time_outs`` (N,) bool: timed out and not terminated (PPO bootstraps these);
            - ``raw_reward``, ``penalty``, ``uncertainty`` (N,): task reward, lambda * u, u;
            - ``terminated`` (N,) bool, ``action`` (N, A) the clipped action, ``next_state`` (N, D) the raw
              next state before any reset (clamped into range; the current state where it was non-finite);
            - ``contacts`` (N, C): the contact head's flags of the next state (only for a model with one);
            - ``log``: batch means ``/imagination/raw_reward``, ``penalty``, ``uncertainty``, ``reward``; the
              terminations of this step by reason (``out_of_range_terminations``, ``nonfinite_terminations``,
              ``task_terminations``, ``learned_terminations``, ``time_outs``; counts); and, over the episodes
              that ended at this step, ``episode_length``, ``episode_raw_return``, ``episode_penalty`` (tensors
              of the finished episodes, so rsl-rl's mean over an iteration is the mean over its episodes).

        Raises:
            ValueError: If ``actions`` is not (N, A).
        """
        if tuple(actions.shape) != (self.num_envs, self.num_actions):
            raise ValueError(
                f"ImaginationEnv.step: actions must have shape ({self.num_envs}, {self.num_actions}), "
                f"got {tuple(actions.shape)}"
            )
        config, state = self.config, self.state
        action = torch.nan_to_num(actions.to(self.device, torch.float32), nan=0.0)
        action = torch.clamp(action, self.action_low, self.action_high)
        normalizer = self.normalizer
        prediction, hidden = self.model.step(
            self.hidden, normalizer.normalize_states(state), normalizer.normalize_actions(action)
        )
        next_state = normalizer.denormalize_states(self._next_state(prediction))
        uncertainty = (epistemic if config.uncertainty == "disagreement" else max_predicted_std)(prediction)

        finite = torch.isfinite(next_state).all(dim=-1) & torch.isfinite(uncertainty)
        next_state = torch.where(finite.unsqueeze(-1), next_state, state)
        uncertainty = torch.where(finite, uncertainty, torch.zeros_like(uncertainty))
        in_range = ((next_state >= self.state_low) & (next_state <= self.state_high)).all(dim=-1)
        next_state = torch.clamp(next_state, self.state_low, self.state_high)

        contacts = contacts_from_head(prediction)
        raw_reward, _ = self.task.reward(state, action, next_state, context=self.context, contacts=contacts)
        raw_reward = torch.nan_to_num(raw_reward, nan=0.0, posinf=0.0, neginf=0.0)
        self.task.advance_context(self.context, action, contacts, self._context_generator)
        penalty = config.penalty_lambda * uncertainty
        rewards = raw_reward - penalty

        no = torch.zeros_like(finite)
        task_done = self.task.terminated(next_state) if config.termination != "learned" else no
        learned_done = prediction.termination_logit.mean(dim=0) > 0.0 if config.termination != "task" else no
        model_done = task_done | learned_done
        nonfinite, out_of_range = ~finite, finite & ~in_range
        terminated = model_done | nonfinite | out_of_range
        self.episode_length_buf = self.episode_length_buf + 1
        time_outs = (self.episode_length_buf >= config.horizon) & ~terminated
        dones = terminated | time_outs

        self.state, self.hidden = next_state, hidden
        self._episode_steps = self._episode_steps + 1
        self._episode_raw_return = self._episode_raw_return + raw_reward
        self._episode_penalty = self._episode_penalty + penalty
        reasons = torch.stack(
            [out_of_range, nonfinite, task_done & finite & in_range, learned_done & finite & in_range, time_outs]
        )
        step_counts = reasons.sum(dim=1)
        self._counts = self._counts + step_counts
        log = {
            f"{LOG_PREFIX}raw_reward": raw_reward.mean(),
            f"{LOG_PREFIX}penalty": penalty.mean(),
            f"{LOG_PREFIX}uncertainty": uncertainty.mean(),
            f"{LOG_PREFIX}reward": rewards.mean(),
        }
        for name, count in zip(_TERMINATION_REASONS, step_counts, strict=True):
            log[f"{LOG_PREFIX}{name}"] = count.float()

        ids = dones.nonzero().squeeze(-1)  # the step's one device-to-host synchronisation
        log[f"{LOG_PREFIX}episode_length"] = self._episode_steps[ids].float()
        log[f"{LOG_PREFIX}episode_raw_return"] = self._episode_raw_return[ids]
        log[f"{LOG_PREFIX}episode_penalty"] = self._episode_penalty[ids]
        if ids.numel():
            self._reset_envs(ids, None)
        extras = {
            "time_outs": time_outs,
            "terminated": terminated,
            "raw_reward": raw_reward,
            "penalty": penalty,
            "uncertainty": uncertainty,
            "action": action,
            "next_state": next_state,
            "log": log,
        }
        if contacts is not None:
            extras["contacts"] = contacts
        return self.get_observations(), rewards, dones.long(), extras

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
        if env_ids is None:
            env_ids = torch.arange(self.num_envs, device=self.device)
        env_ids = env_ids.to(self.device, torch.long).reshape(-1)
        if histories is not None:
            expected = (env_ids.numel(), self.config.history)
            if tuple(histories.states.shape) != (*expected, self.task.state_dim) or tuple(histories.actions.shape) != (
                *expected,
                self.task.action_dim,
            ):
                raise ValueError(
                    f"ImaginationEnv.reset: histories must have states {(*expected, self.task.state_dim)} and "
                    f"actions {(*expected, self.task.action_dim)}, got {tuple(histories.states.shape)} and "
                    f"{tuple(histories.actions.shape)}"
                )
        if env_ids.numel():
            self._reset_envs(env_ids, histories)

    def reseed(self, seed: int) -> None:
        """Reseeds the span draws, the head draws / samples and the context's draws (e.g. before a reset, for
        reproducible episodes)."""
        self._rng = np.random.default_rng(seed)
        self._generator.manual_seed(seed)
        self._context_generator.manual_seed(seed + CONTEXT_SEED_OFFSET)

    def sample_histories(self, count: int) -> Batch:
        """``count`` spans of ``history`` rows drawn uniformly from the start rows (normalized, on the device)."""
        starts = self._start_rows[self._rng.integers(self._start_rows.size, size=count)]
        return self.windows.rows(starts, self.config.history)

    def _reset_envs(self, env_ids: Tensor, histories: Batch | None) -> None:
        """Warms the GRU on the K histories and scatters hidden, state, head and counters into env_ids (K,); resets
        their context from the histories (``task.reset_context`` with the history's actions and contacts)."""
        if histories is None:
            histories = self.sample_histories(env_ids.numel())
        states = histories.states.to(self.device)
        actions = histories.actions.to(self.device)
        _, hidden = self.model.encode(states[:, :-1], actions[:, :-1])
        self.hidden = self.hidden.index_copy(self._batch_dim, env_ids, hidden)
        self.state = self.state.index_copy(0, env_ids, self.normalizer.denormalize_states(states[:, -1]))
        heads = torch.randint(self.num_members, (env_ids.numel(),), device=self.device, generator=self._generator)
        self.head = self.head.index_copy(0, env_ids, heads)
        self.start_row = self.start_row.index_copy(0, env_ids, histories.index.to(self.device, torch.long))
        self.episode_length_buf = self.episode_length_buf.index_fill(0, env_ids, 0)
        self._episode_steps = self._episode_steps.index_fill(0, env_ids, 0)
        self._episode_raw_return = self._episode_raw_return.index_fill(0, env_ids, 0.0)
        self._episode_penalty = self._episode_penalty.index_fill(0, env_ids, 0.0)
        contacts = None if histories.contacts is None else histories.contacts.to(self.device)
        history_actions = self.normalizer.denormalize_actions(actions)
        self.task.reset_context(self.context, env_ids, self._context_generator, history_actions, contacts)

    # ------------------------------------------------------------------------------------------------------
    # helpers
    # ------------------------------------------------------------------------------------------------------

    def _next_state(self, prediction: Any) -> Tensor:
        """The normalized next state (N, D) per ``config.prediction``, from members (E, N, D)."""
        if self.config.prediction == "mean":
            return prediction.mean.mean(dim=0)
        index = self.head.view(1, -1, 1).expand(1, -1, prediction.mean.shape[-1])
        mean = prediction.mean.gather(0, index).squeeze(0)
        if self.config.prediction == "random_head":
            return mean
        std = prediction.log_std.gather(0, index).squeeze(0).exp()
        noise = torch.randn(mean.shape, device=self.device, generator=self._generator)
        return mean + std * noise

    def termination_counts(self) -> dict[str, int]:
        """Terminations since construction by reason (``out_of_range_terminations`` ... ``time_outs``)."""
        return dict(zip(_TERMINATION_REASONS, (int(c) for c in self._counts.cpu()), strict=True))

    def describe(self) -> dict[str, Any]:
        """Everything that defines this imagined environment, for every artifact made with it (plain data)."""
        model = self.model
        return {
            "imagination": to_dict(self.config),
            "penalty_lambda": self.config.penalty_lambda,
            "uncertainty": self.config.uncertainty,
            "task": self.task.name,
            "world_model": {
                "path": str(self.world_model.path),
                "model_config": to_dict(model.config),
                "num_members": self.num_members,
                "has_termination": model.has_termination,
            },
            "device": str(self.device),
            "action_range": [self.action_low.tolist(), self.action_high.tolist()],
            "num_start_rows": int(self._start_rows.size),
            "start_segments": len(self.windows.segment_ids),
        }


def make_imagination_env(
    config: ImaginationConfig, world_model: LoadedWorldModel, task: Task | None = None, data_path: str | None = None
) -> ImaginationEnv:
    """An :class:`ImaginationEnv` on the world model's own dataset and split (from its training config).

    Start histories come from ``config.start_split``; the range check always uses the training split's states.

    Args:
        config: The imagined environment.
        world_model: A loaded world model (``worldmodel.checkpoint.load_world_model``).
        task: The task; None builds the one the model's dataset was collected on.
        data_path: The dataset folder, when it moved since training; None uses the training config's.

    Raises:
        ConfigError: If the training config has no data section.
        DatasetError: If the dataset is missing or does not give both splits.
    """
    if "data" not in world_model.config:
        raise ConfigError(f"{world_model.path}: the training config has no data section; pass data_path")
    data = dict(world_model.config["data"])
    if data_path is not None:
        data["path"] = str(data_path)
    data_config = from_dict(DataConfig, data, f"{world_model.path}: config.data")
    device = resolve_device(config.device)
    dataset, _, train, val = load_splits(data_config, device, normalizer=world_model.normalizer)
    bounds = data_state_bounds(dataset, train.segment_ids)
    windows = train if config.start_split == "train" else val
    return ImaginationEnv(config, world_model, task or make_task(world_model.meta.task), windows, bounds)


_TERMINATION_REASONS = (
    "out_of_range_terminations",
    "nonfinite_terminations",
    "task_terminations",
    "learned_terminations",
    "time_outs",
)
"""Names of the termination counters, in the order of ``ImaginationEnv._counts``."""
