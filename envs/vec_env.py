"""``GymVecEnv``: N gymnasium simulators of one :class:`~envs.task.Task` behind rsl-rl's ``VecEnv``.

MuJoCo steps one model at a time, so the N envs are stepped in a plain Python loop (``SyncVectorEnv``
would add its own bookkeeping and an autoreset mode we would have to undo to see the final states).
Torch tensors are built once per step from NumPy buffers.

Episode semantics (documented once, here):

- An episode ends when the task terminates (Ant: unhealthy, gymnasium's ``terminate_when_unhealthy=True``)
  or times out after ``task.episode_length`` steps (counted in ``episode_length_buf``, so rsl-rl's
  ``init_at_random_ep_len`` shortens first episodes as it expects). Finished envs are reset at once.
- ``dones = terminated | truncated``; ``extras["time_outs"] = truncated & ~terminated`` so PPO bootstraps
  only real time-outs.
- Actions are clipped to the action space bounds before stepping; the clipped action is what the
  simulator applies, what the reward's control cost sees and what :class:`Transition` reports.
- Every step reports the full transition in ``extras["transition"]``, with the true final state of an
  episode (before the automatic reset), for recorders such as the collector.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

if TYPE_CHECKING:  # envs.task builds its default vectorized env from this module, so no runtime import back
    from envs.task import Task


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


class GymVecEnv(VecEnv):
    """``num_envs`` simulators of ``task``; observations ``{"policy": task.policy_observation(state)}``.

    Args:
        task: The task whose ``make_env`` builds each simulator.
        num_envs: N, number of simulators (>= 1).
        seed: Env i is first reset with ``seed + i``; later resets continue its own generator.
        device: Device of the returned tensors.

    Raises:
        ValueError: If ``num_envs < 1``.
    """

    def __init__(self, task: Task, num_envs: int, seed: int = 0, device: str | torch.device = "cpu") -> None:
        if num_envs < 1:
            raise ValueError(f"GymVecEnv: num_envs must be >= 1, got {num_envs}")
        self.task = task
        self.num_envs = num_envs
        self.num_actions = task.action_dim
        self.max_episode_length = task.episode_length
        self.device = torch.device(device)
        self.cfg = {"task": task.name, "num_envs": num_envs, "seed": seed}
        self.envs = [task.make_env() for _ in range(num_envs)]
        space = self.envs[0].action_space
        self._action_low = np.asarray(space.low, dtype=np.float64)
        self._action_high = np.asarray(space.high, dtype=np.float64)
        self._states = np.empty((num_envs, task.state_dim), dtype=np.float64)
        for i, env in enumerate(self.envs):
            obs, _ = env.reset(seed=seed + i)
            self._states[i] = task.state_from_env(env, obs)
        self.episode_length_buf = torch.zeros(num_envs, dtype=torch.long, device=self.device)
        self._episode_return = np.zeros(num_envs, dtype=np.float64)
        self._episode_length = np.zeros(num_envs, dtype=np.int64)

    @property
    def states(self) -> np.ndarray:
        """Current task states (a copy). Shape: (N, D) float64."""
        return self._states.copy()

    def set_state(self, index: int, state: np.ndarray) -> None:
        """Puts simulator ``index`` into the task state ``state`` (D,) (its episode goes on from there)."""
        self.task.set_state(self.envs[index], state)
        self._states[index] = np.asarray(state, dtype=np.float64)

    def get_observations(self) -> TensorDict:
        """``{"policy": (N, O)}`` for the current states."""
        states = torch.as_tensor(self._states, dtype=torch.float32, device=self.device)
        return TensorDict({"policy": self.task.policy_observation(states)}, batch_size=[self.num_envs])

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        """Steps every simulator once and resets those whose episode ended.

        Args:
            actions: Shape: (N, A).

        Returns:
            observations ``{"policy": (N, O)}`` (after resets), rewards (N,), dones (N,), extras with
            ``time_outs`` (N,), ``log`` (mean ``/episode/return`` and ``/episode/length`` of the episodes that
            ended at this step, when any did) and ``transition`` (:class:`Transition`).

        Raises:
            ValueError: If ``actions`` is not of shape (N, A).
        """
        if tuple(actions.shape) != (self.num_envs, self.num_actions):
            raise ValueError(
                f"GymVecEnv.step: actions must have shape ({self.num_envs}, {self.num_actions}), "
                f"got {tuple(actions.shape)}"
            )
        applied = np.clip(actions.detach().cpu().numpy().astype(np.float64), self._action_low, self._action_high)
        states = self._states.copy()
        next_states = np.empty_like(states)
        rewards = np.empty(self.num_envs, dtype=np.float64)
        terminated = np.zeros(self.num_envs, dtype=bool)
        truncated = np.zeros(self.num_envs, dtype=bool)
        lengths = self.episode_length_buf.cpu().numpy() + 1
        for i, env in enumerate(self.envs):
            obs, reward, term, trunc, _ = env.step(applied[i])
            next_states[i] = self.task.state_from_env(env, obs)
            rewards[i] = reward
            terminated[i] = term
            truncated[i] = (trunc or lengths[i] >= self.max_episode_length) and not term
            if term or truncated[i]:
                obs, _ = env.reset()
                self._states[i] = self.task.state_from_env(env, obs)
            else:
                self._states[i] = next_states[i]
        dones = terminated | truncated

        self._episode_return += rewards
        self._episode_length += 1
        log: dict[str, torch.Tensor] = {}
        if dones.any():
            log["/episode/return"] = torch.as_tensor(self._episode_return[dones], dtype=torch.float32)
            log["/episode/length"] = torch.as_tensor(self._episode_length[dones], dtype=torch.float32)
            self._episode_return[dones] = 0.0
            self._episode_length[dones] = 0
        lengths[dones] = 0
        self.episode_length_buf = torch.as_tensor(lengths, dtype=torch.long, device=self.device)

        extras = {
            "time_outs": torch.as_tensor(truncated, device=self.device),
            "log": log,
            "transition": Transition(states, applied, next_states, rewards, terminated, truncated),
        }
        return (
            self.get_observations(),
            torch.as_tensor(rewards, dtype=torch.float32, device=self.device),
            torch.as_tensor(dones, dtype=torch.long, device=self.device),
            extras,
        )

    def close(self) -> None:
        """Closes every simulator."""
        for env in self.envs:
            env.close()


class VecEnvWrapper(VecEnv):
    """A pass-through rsl-rl :class:`VecEnv`: subclasses override :meth:`step` to look at every transition.

    The attributes rsl-rl reads (``num_envs``, ``num_actions``, ``max_episode_length``, ``device``, ``cfg``) are
    copied from the wrapped env; ``episode_length_buf`` is delegated, so ``init_at_random_ep_len`` reaches it.
    """

    def __init__(self, env: VecEnv) -> None:
        self.env = env
        self.num_envs = env.num_envs
        self.num_actions = env.num_actions
        self.max_episode_length = env.max_episode_length
        self.device = env.device
        self.cfg = env.cfg

    @property
    def episode_length_buf(self) -> torch.Tensor:  # type: ignore[override]  # delegated to the wrapped env
        return self.env.episode_length_buf

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        self.env.episode_length_buf = value

    def get_observations(self) -> TensorDict:
        return self.env.get_observations()

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        return self.env.step(actions)
