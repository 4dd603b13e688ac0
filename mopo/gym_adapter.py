"""Gymnasium views of an :class:`~mopo.imagination.ImaginationEnv`, so that other RL libraries can train on it.

- :class:`ImaginationVectorEnv` is a ``gymnasium.vector.VectorEnv``: NumPy in and out, ``single_observation_space``
  and ``single_action_space`` are ``Box`` es, ``reset(seed=...) -> (obs, info)``,
  ``step(actions) -> (obs, rewards, terminations, truncations, infos)``; ``truncations`` are the imagination
  time-outs. Two autoreset modes (``metadata["autoreset_mode"]``, https://farama.org/Vector-Autoreset-Mode):

  - ``NEXT_STEP`` (default, gymnasium's own, the one its observation wrappers accept): a finished env returns
    its terminal observation; on the next ``step`` it ignores its action and returns its new start observation
    with reward 0. The imagination has already reset it, so that step's imagined transition of the env is
    discarded by restarting it from the same history (same state and warmed hidden state; the head is redrawn).
    The discarded transitions still count in the imagination's termination counters and ``log``.
  - ``SAME_STEP``: the returned observation of a finished env is already its new start; the terminal one is in
    ``infos["final_obs"]`` (object array, ``None`` elsewhere, mask ``infos["_final_obs"]``), as
    ``SyncVectorEnv(autoreset_mode=SAME_STEP)``. No transition is discarded.
- :class:`ImaginationSingleEnv` is a ``gymnasium.Env`` over a one-env imagination (for single-env tools and
  ``gymnasium.utils.env_checker.check_env``; gymnasium 1.4 has no checker for vector envs).

Every step's infos carry ``raw_reward``, ``penalty`` and ``uncertainty`` (N,) float32 arrays with their masks,
and ``imagination`` in ``metadata`` is :meth:`ImaginationEnv.describe` (uncertainty kind, lambda, ...).
Rewards are float32, observations float32; the world model runs on the imagination's device.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from mopo.imagination import ImaginationEnv


def observation_space(env: ImaginationEnv) -> spaces.Box:
    """The Box of one env's observation: the range-check bounds where the task observes the state itself (every
    returned state lies in them), else unbounded."""
    low, high = env.state_low.unsqueeze(0), env.state_high.unsqueeze(0)
    if torch.equal(env.task.policy_observation(low), low) and torch.equal(env.task.policy_observation(high), high):
        return spaces.Box(low[0].cpu().numpy(), high[0].cpu().numpy(), dtype=np.float32)
    return spaces.Box(-np.inf, np.inf, (env.task.observation_dim,), np.float32)


class ImaginationVectorEnv(VectorEnv):
    """``gymnasium.vector.VectorEnv`` over the N envs of an :class:`ImaginationEnv` (module docstring).

    Args:
        env: The imagined environment; its config's ``num_envs`` is this vector env's.
        autoreset_mode: ``AutoresetMode.NEXT_STEP`` or ``AutoresetMode.SAME_STEP``.

    Raises:
        ValueError: For ``AutoresetMode.DISABLED`` (the imagination always resets finished envs).
    """

    def __init__(self, env: ImaginationEnv, autoreset_mode: AutoresetMode = AutoresetMode.NEXT_STEP) -> None:
        if autoreset_mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
            raise ValueError(
                f"ImaginationVectorEnv: autoreset_mode must be NEXT_STEP or SAME_STEP, got {autoreset_mode}"
            )
        self.env = env
        self.autoreset_mode = autoreset_mode
        self._pending = np.zeros(env.num_envs, dtype=bool)
        self.num_envs = env.num_envs
        self.single_observation_space = observation_space(env)
        low, high = env.action_low.cpu().numpy(), env.action_high.cpu().numpy()
        self.single_action_space = spaces.Box(low, high, dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.metadata = {"autoreset_mode": autoreset_mode, "render_modes": [], "imagination": env.describe()}

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Restarts every env from a fresh real history; ``seed`` reseeds the imagination's generators.

        Raises:
            ValueError: If ``options`` is given (none are supported).
        """
        if options:
            raise ValueError(f"ImaginationVectorEnv.reset: no options are supported, got {sorted(options)}")
        super().reset(seed=seed)
        if seed is not None:
            self.env.reseed(seed)
        self.env.reset()
        self._pending[:] = False
        return self._numpy(self.env.get_observations()["policy"]), {}

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Steps every env once. ``actions``: (N, A) -> obs (N, O), rewards, terminations, truncations (N,)."""
        env = self.env
        actions = torch.as_tensor(np.asarray(actions, dtype=np.float32), device=env.device)
        pending = self._pending.copy()
        if pending.any():
            pending_ids = torch.from_numpy(np.flatnonzero(pending)).to(env.device)
            pending_starts = env.start_row[pending_ids].cpu().numpy()
        obs, rewards, _, extras = env.step(actions.reshape(self.num_envs, -1))
        observations, rewards = self._numpy(obs["policy"]), self._numpy(rewards)
        terminations = self._numpy(extras["terminated"])
        truncations = self._numpy(extras["time_outs"])
        if pending.any():  # NEXT_STEP: these envs only restart, from the history they were reset to
            env.reset(pending_ids, env.windows.rows(pending_starts, env.config.history))
            observations = self._numpy(env.get_observations()["policy"])
            rewards[pending], terminations[pending], truncations[pending] = 0.0, False, False
        infos: dict[str, Any] = {}
        for key in ("raw_reward", "penalty", "uncertainty"):
            infos[key], infos[f"_{key}"] = self._numpy(extras[key]), ~pending
        done = terminations | truncations
        if done.any():
            final = self._numpy(env.task.policy_observation(extras["next_state"]))
            if self.autoreset_mode == AutoresetMode.NEXT_STEP:
                observations[done] = final[done]
            else:
                final_obs = np.full(self.num_envs, None, dtype=object)
                for i in np.flatnonzero(done):  # gymnasium's format: an object array of per-env observations
                    final_obs[i] = final[i]
                final_info = np.full(self.num_envs, None, dtype=object)
                final_info[done] = [{} for _ in range(int(done.sum()))]
                infos.update(final_obs=final_obs, _final_obs=done, final_info=final_info, _final_info=done.copy())
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            self._pending = done
        return observations, rewards, terminations, truncations, infos

    @staticmethod
    def _numpy(tensor: torch.Tensor) -> np.ndarray:
        """A NumPy copy (never a view of the imagination's buffers)."""
        return tensor.detach().cpu().numpy().copy()


class ImaginationSingleEnv(gymnasium.Env):
    """``gymnasium.Env`` over a one-env :class:`ImaginationEnv` (it resets itself when an episode ends; the
    terminal observation is in ``info["final_obs"]``).

    Args:
        env: An imagined environment with ``num_envs == 1``.

    Raises:
        ValueError: If ``env.num_envs != 1``.
    """

    def __init__(self, env: ImaginationEnv) -> None:
        if env.num_envs != 1:
            raise ValueError(
                f"ImaginationSingleEnv needs an imagination with num_envs=1, got {env.num_envs}; "
                "use ImaginationVectorEnv for more"
            )
        self.vector = ImaginationVectorEnv(env, AutoresetMode.SAME_STEP)
        self.observation_space = self.vector.single_observation_space
        self.action_space = self.vector.single_action_space
        self.metadata = {"render_modes": [], "imagination": env.describe()}

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        obs, _ = self.vector.reset(seed=seed, options=options)
        return obs[0], {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        obs, rewards, terminations, truncations, infos = self.vector.step(np.asarray(action)[None])
        info = {key: float(infos[key][0]) for key in ("raw_reward", "penalty", "uncertainty")}
        if "final_obs" in infos:
            info["final_obs"] = infos["final_obs"][0]
        return obs[0], float(rewards[0]), bool(terminations[0]), bool(truncations[0]), info
