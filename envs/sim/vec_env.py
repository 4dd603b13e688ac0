"""``GymVecEnv``: N gymnasium simulators of one :class:`~envs.tasks.task.Task` behind rsl-rl's ``VecEnv``.

A :class:`~envs.sim.stepping.TaskVecEnv` over a :class:`~envs.sim.stepping.GymStepper` (a Python loop over
``task.make_env()``); episode semantics, action clipping and the reported :class:`~envs.sim.stepping.Transition` are
documented once in :mod:`envs.sim.stepping`. Ant terminates when unhealthy (gymnasium's ``terminate_when_unhealthy``).
"""

from __future__ import annotations

import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from envs.sim.stepping import GymStepper, TaskVecEnv, Transition
from envs.tasks.task import Task

__all__ = ["GymVecEnv", "Transition", "VecEnvWrapper"]


class GymVecEnv(TaskVecEnv):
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
        cfg = {"task": task.name, "num_envs": num_envs, "seed": seed}
        super().__init__(task, GymStepper(task, num_envs, seed), device, cfg)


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
