"""Stepping N simulators of one :class:`~envs.tasks.task.Task`, and the episode bookkeeping on top (one home for both).

Every loop that steps a task's simulators goes through a :class:`TaskStepper`: the rsl-rl vectorized envs
(:class:`~envs.sim.vec_env.GymVecEnv`, :class:`~envs.sim.batched_sim.BatchedVecEnv`, both :class:`TaskVecEnv`) and the
simulator side of the policy evaluation (:class:`~mopo.evaluation.backends.SimulatorBackend`). A stepper only moves
physics: it clips nothing, counts nothing and never resets on its own. Three implementations:

- :class:`GymStepper` (here): one ``task.make_env()`` per env, stepped in a Python loop (any task);
- :class:`~envs.sim.batched_sim.BatchedStepper`: all N envs in one ``mujoco.rollout`` call (tasks with a batched
  physics side, :class:`~envs.sim.batched_sim.BatchedPhysicsTask`: ANYmal);
- :class:`~envs.sim.batched_gym.BatchedGymStepper`: all N envs in one ``mujoco.batch`` call, with :class:`GymStepper`'s
  numbers (gymnasium tasks with a batched side, :class:`~envs.sim.batched_gym.BatchedGymTask`: ant27, HalfCheetah).

Episode semantics (documented once, here; :class:`EpisodeCounter` implements them):

- An episode ends when the task terminates or times out after ``task.episode_length`` steps (counted in
  ``episode_length_buf``, so rsl-rl's ``init_at_random_ep_len`` shortens first episodes as it expects) or at the
  simulator's own time limit. Finished envs are reset at once (:class:`TaskVecEnv`).
- ``dones = terminated | truncated``; ``truncated`` (``extras["time_outs"]``) excludes terminated envs, so PPO
  bootstraps only real time-outs.
- Every step reports the full transition in ``extras["transition"]``, with the true final state of an episode
  (before the automatic reset), for recorders such as the collector.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import gymnasium
import numpy as np
import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from envs.tasks.task import Task


@dataclass(frozen=True)
class Transition:
    """One vectorized simulator step, in NumPy, as the collector stores it.

    Attributes:
        states: Task states s_t before the step. Shape: (N, D) float64.
        actions: Applied (clipped) actions a_t. Shape: (N, A) float64.
        next_states: States s_{t+1} after the step, before any automatic reset. Shape: (N, D) float64.
        rewards: Simulator rewards r_t. Shape: (N,) float64.
        terminated: s_{t+1} is terminal. Shape: (N,) bool.
        truncated: The episode timed out at s_{t+1} (and did not terminate). Shape: (N,) bool.
        contacts: Contact flags of s_t, for tasks with contacts (``task.contact_dim`` C > 0). Shape: (N, C).
        next_contacts: Contact flags of s_{t+1}, before any automatic reset. Shape: (N, C).
    """

    states: np.ndarray
    actions: np.ndarray
    next_states: np.ndarray
    rewards: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    contacts: np.ndarray | None = None
    next_contacts: np.ndarray | None = None


@dataclass(frozen=True)
class SimStep:
    """What a :class:`TaskStepper` returns for one step of its N envs (NumPy, float64 unless noted).

    Attributes:
        next_states: States after the step (an env not stepped keeps its state). Shape: (N, D).
        rewards: The simulator's reward (0 for an env not stepped). Shape: (N,).
        terminated: The simulator's termination flag. Shape: (N,) bool.
        time_limit: The simulator's own time limit was reached (gymnasium's ``truncated``). Shape: (N,) bool.
        contacts: Contact flags of ``next_states``, or None for a task without them. Shape: (N, C).
        terms: Reward term name -> (N,), where the simulator reports them (the batched one).
    """

    next_states: np.ndarray
    rewards: np.ndarray
    terminated: np.ndarray
    time_limit: np.ndarray
    contacts: np.ndarray | None = None
    terms: dict[str, np.ndarray] = field(default_factory=dict)


class TaskStepper(Protocol):
    """N simulators of one task: moves physics, reports states; clipping, counting and resets are the caller's."""

    num_envs: int
    action_low: np.ndarray
    """(A,) float64, the action box of the simulator."""
    action_high: np.ndarray
    context: Any
    """The simulator's own task context (``task.initial_context``), or None when the task has none."""

    @property
    def states(self) -> np.ndarray:
        """Current task states (a view). Shape: (N, D) float64."""
        ...

    @property
    def contacts(self) -> np.ndarray | None:
        """Current contact flags (a view), or None. Shape: (N, C)."""
        ...

    def step(self, applied: np.ndarray, active: np.ndarray | None = None) -> SimStep:
        """Steps the envs ``active`` ((N,) bool; None: all) with clipped actions ``applied`` (N, A)."""
        ...

    def reset(self, env_ids: np.ndarray, seeds: list[int] | None = None) -> None:
        """The task's reset distribution for ``env_ids`` (M,); ``seeds`` (M,) reseed them first."""
        ...

    def set_states(self, env_ids: np.ndarray, states: np.ndarray) -> None:
        """Puts the envs ``env_ids`` (M,) into the task states ``states`` (M, D) (``Task.set_state``)."""
        ...

    def close(self) -> None: ...


class GymStepper:
    """``num_envs`` gymnasium simulators of ``task`` (``task.make_env()``), stepped one after the other.

    MuJoCo's gymnasium envs step one model at a time, so this is a plain Python loop (``SyncVectorEnv`` would add
    its own bookkeeping and an autoreset mode we would have to undo to see the final states). Contacts are each
    step's ``info["contacts"]`` for tasks with ``contact_dim > 0``.

    Args:
        task: The task.
        num_envs: N (>= 1).
        seed: Env i is first reset with ``seed + i``; later resets continue its own generator.
        make_env: Builds one simulator of the task (:func:`envs.sim.make.make_env` for a task without a gymnasium env
            of its own); default ``task.make_env``.
    """

    context = None

    def __init__(
        self, task: Task, num_envs: int, seed: int = 0, make_env: Callable[[], gymnasium.Env] | None = None
    ) -> None:
        self.task = task
        self.num_envs = num_envs
        self.envs = [(make_env or task.make_env)() for _ in range(num_envs)]
        space = self.envs[0].action_space
        self.action_low = np.asarray(space.low, dtype=np.float64)
        self.action_high = np.asarray(space.high, dtype=np.float64)
        self._states = np.empty((num_envs, task.state_dim), dtype=np.float64)
        self._contacts = np.zeros((num_envs, task.contact_dim)) if task.contact_dim else None
        self.reset(np.arange(num_envs), [seed + i for i in range(num_envs)])

    @property
    def states(self) -> np.ndarray:
        return self._states

    @property
    def contacts(self) -> np.ndarray | None:
        return self._contacts

    def step(self, applied: np.ndarray, active: np.ndarray | None = None) -> SimStep:
        rewards = np.zeros(self.num_envs, dtype=np.float64)
        terminated = np.zeros(self.num_envs, dtype=bool)
        time_limit = np.zeros(self.num_envs, dtype=bool)
        ids = range(self.num_envs) if active is None else np.flatnonzero(active)
        for i in ids:
            env = self.envs[i]
            obs, rewards[i], terminated[i], time_limit[i], info = env.step(applied[i])
            self._states[i] = self.task.state_from_env(env, obs)
            if self._contacts is not None:
                self._contacts[i] = info["contacts"]
        contacts = None if self._contacts is None else self._contacts.copy()
        return SimStep(self._states.copy(), rewards, terminated, time_limit, contacts)

    def reset(self, env_ids: np.ndarray, seeds: list[int] | None = None) -> None:
        for k, i in enumerate(env_ids):
            env = self.envs[i]
            obs, info = env.reset() if seeds is None else env.reset(seed=seeds[k])
            self._states[i] = self.task.state_from_env(env, obs)
            if self._contacts is not None:
                self._contacts[i] = info["contacts"]

    def set_states(self, env_ids: np.ndarray, states: np.ndarray) -> None:
        for i, state in zip(env_ids, states, strict=True):
            self.task.set_state(self.envs[i], state)
            self._states[i] = state

    def close(self) -> None:
        for env in self.envs:
            env.close()


@dataclass(frozen=True)
class EpisodeEnds:
    """Which episodes one step ended (module docstring). Shapes: (N,) bool; ``log`` as rsl-rl reads it."""

    truncated: np.ndarray
    dones: np.ndarray
    log: dict[str, torch.Tensor]


class EpisodeCounter:
    """Time-outs, running returns and lengths of N episodes with automatic resets (module docstring).

    Args:
        num_envs: N.
        max_episode_length: Time-out in steps (``task.episode_length``).
        device: Device of ``episode_length_buf``.
    """

    def __init__(self, num_envs: int, max_episode_length: int, device: torch.device) -> None:
        self.max_episode_length = max_episode_length
        self.device = device
        self.episode_length_buf = torch.zeros(num_envs, dtype=torch.long, device=device)
        """Steps into the current episode (rsl-rl reads and, with ``init_at_random_ep_len``, writes it). (N,)."""
        self._return = np.zeros(num_envs, dtype=np.float64)
        self._length = np.zeros(num_envs, dtype=np.int64)

    def end_step(self, rewards: np.ndarray, terminated: np.ndarray, time_limit: np.ndarray) -> EpisodeEnds:
        """Counts one step of rewards (N,) and says which episodes ended; restarts their counts.

        ``log`` holds ``/episode/return`` and ``/episode/length`` (K,) of the K ended episodes, when K > 0.
        """
        lengths = self.episode_length_buf.cpu().numpy() + 1
        truncated = (time_limit | (lengths >= self.max_episode_length)) & ~terminated
        dones = terminated | truncated
        self._return += rewards
        self._length += 1
        log: dict[str, torch.Tensor] = {}
        if dones.any():
            log["/episode/return"] = torch.as_tensor(self._return[dones], dtype=torch.float32)
            log["/episode/length"] = torch.as_tensor(self._length[dones], dtype=torch.float32)
            self._return[dones] = 0.0
            self._length[dones] = 0
        lengths[dones] = 0
        self.episode_length_buf = torch.as_tensor(lengths, dtype=torch.long, device=self.device)
        return EpisodeEnds(truncated, dones, log)


class TaskVecEnv(VecEnv):
    """A :class:`TaskStepper` behind rsl-rl's ``VecEnv``, with automatic resets (module docstring).

    Observations are ``{"policy": task.policy_observation(state, context=stepper.context)}``. Actions are clipped
    to the stepper's action box before stepping; the clipped action is what the simulator applies and what
    :class:`Transition` reports. ``extras["log"]`` holds the ended episodes' ``/episode/return`` and
    ``/episode/length`` and, where the stepper reports reward terms, their batch means as ``/reward/<term>``.

    Args:
        task: The task.
        stepper: Its N simulators.
        device: Device of the returned tensors.
        cfg: rsl-rl's ``cfg`` entry (plain data describing the env).
    """

    def __init__(self, task: Task, stepper: TaskStepper, device: str | torch.device, cfg: dict[str, Any]) -> None:
        self.task = task
        self.stepper = stepper
        self.num_envs = stepper.num_envs
        self.num_actions = task.action_dim
        self.max_episode_length = task.episode_length
        self.device = torch.device(device)
        self.cfg = cfg
        self.episodes = EpisodeCounter(self.num_envs, task.episode_length, self.device)

    @property
    def episode_length_buf(self) -> torch.Tensor:  # type: ignore[override]  # kept by the episode counter
        return self.episodes.episode_length_buf

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        self.episodes.episode_length_buf = value

    def get_observations(self) -> TensorDict:
        """``{"policy": (N, O)}`` for the current states (and context)."""
        context = self.stepper.context
        device = "cpu" if context is not None else self.device  # a context lives on the CPU
        states = torch.as_tensor(self.stepper.states, dtype=torch.float32, device=device)
        observation = self.task.policy_observation(states, context=context).to(self.device)
        return TensorDict({"policy": observation}, batch_size=[self.num_envs])

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        """Steps every simulator once and resets those whose episode ended.

        Args:
            actions: Shape: (N, A).

        Returns:
            observations ``{"policy": (N, O)}`` (after resets), rewards (N,), dones (N,), extras with ``time_outs``
            (N,), ``log`` and ``transition`` (:class:`Transition`).

        Raises:
            ValueError: If ``actions`` is not of shape (N, A).
        """
        if tuple(actions.shape) != (self.num_envs, self.num_actions):
            raise ValueError(
                f"{type(self).__name__}.step: actions must have shape ({self.num_envs}, {self.num_actions}), "
                f"got {tuple(actions.shape)}"
            )
        stepper = self.stepper
        applied = np.clip(actions.detach().cpu().numpy().astype(np.float64), stepper.action_low, stepper.action_high)
        states = stepper.states.copy()
        contacts = None if stepper.contacts is None else stepper.contacts.copy()
        result = stepper.step(applied)
        ends = self.episodes.end_step(result.rewards, result.terminated, result.time_limit)
        log = {f"/reward/{name}": torch.tensor(float(value.mean())) for name, value in result.terms.items()}
        log.update(ends.log)
        if ends.dones.any():
            stepper.reset(np.flatnonzero(ends.dones))
        transition = Transition(
            states,
            applied,
            result.next_states,
            result.rewards,
            result.terminated,
            ends.truncated,
            contacts,
            result.contacts,
        )
        time_outs = torch.as_tensor(ends.truncated, device=self.device)
        extras = {"time_outs": time_outs, "log": log, "transition": transition}
        return (
            self.get_observations(),
            torch.as_tensor(result.rewards, dtype=torch.float32, device=self.device),
            torch.as_tensor(ends.dones, dtype=torch.long, device=self.device),
            extras,
        )

    def close(self) -> None:
        """Closes the simulators."""
        self.stepper.close()
