"""Gymnasium views of an :class:`~mopo.imagination.env.ImaginationEnv`, so that other RL libraries can train on it.

:class:`ImaginationVectorEnv` is a ``gymnasium.vector.VectorEnv`` that returns, for each autoreset mode
(``metadata["autoreset_mode"]``, https://farama.org/Vector-Autoreset-Mode), what gymnasium 1.x's own
``SyncVectorEnv`` returns for that mode over N sub-envs whose step info is ``{"raw_reward", "penalty",
"uncertainty"}`` (NumPy float32 scalars) and whose reset info is ``{}`` (``tests/mopo/test_gym_semantics.py``
checks this side by side against a real ``SyncVectorEnv``):

- ``step(actions (N, A)) -> obs (N, O) float32, rewards (N,) float64, terminations (N,) bool, truncations (N,)
  bool, infos``. Rewards are float64 because ``SyncVectorEnv`` stores every sub-env's reward in a float64 array;
  the imagination computes them in float32. ``truncations`` are the imagination's time-outs.
- Infos follow gymnasium's ``VectorEnv._add_info``: a key is present only when at least one env reports it; its
  value is an (N,) array (0 where not reported) and ``infos["_" + key]`` its (N,) bool mask. The per-step keys
  are ``raw_reward``, ``penalty`` and ``uncertainty`` (float32): the task reward, ``lambda * u`` and ``u``.
- ``NEXT_STEP`` (default, gymnasium's own, the one its observation wrappers accept): a finished env returns its
  terminal observation; on the next ``step`` it ignores its action and returns its new start observation with
  reward 0, ``False`` flags and no infos (its masks are ``False``: the reset info is ``{}``). The imagination has
  already reset it, so that step's imagined transition of the env is discarded by restarting it from the same
  history (same state and warmed hidden state; the head is redrawn). The discarded transitions still count in
  the imagination's termination counters and ``log``.
- ``SAME_STEP``: a finished env returns its new start observation; ``infos["final_obs"]`` is an (N,) object
  array holding the terminal observation (an (O,) float32 array) of each finished env and ``None`` elsewhere,
  ``infos["final_info"]`` the finished envs' step infos as a nested masked dict (``final_info["raw_reward"]``
  (N,) float32 with ``final_info["_raw_reward"]``), each with its mask ``_final_obs`` / ``_final_info``. The top
  level infos of a finished env are its reset info, so its top-level masks are ``False``. No step is discarded.
- ``DISABLED``: a finished env returns its terminal observation and stays finished: stepping it raises until
  ``reset(options={"reset_mask": mask})`` restarts it (``SyncVectorEnv`` asserts there).
- ``reset(seed=None, options=None) -> (obs, {})``. ``options={"reset_mask": mask}`` ((N,) bool, at least one
  ``True``, valid in every mode) restarts only the masked envs from fresh real histories; the others keep their
  last observation. ``seed`` reseeds the imagination's generators, which every env's later draws share. The
  caller's ``options`` are never modified (``SyncVectorEnv`` pops ``reset_mask`` from them, which makes an outer
  ``RecordEpisodeStatistics`` clear every env's statistics on a partial reset: gymnasium PR #1696).
- Terminal observations are the imagination's ``extras["final_observation"]``: the policy's observation of the
  last state with the task context from before the reset (ANYmal's command and previous action included).
- gymnasium's vector ``RecordEpisodeStatistics`` puts ``episode`` (``r``, ``l``, ``t``) and ``_episode`` at the
  top level of the infos in every mode, as over ``SyncVectorEnv``.
- ``record_episode_statistics=True`` gives instead what ``SyncVectorEnv`` gives over sub-envs each wrapped in
  gymnasium's (per-env) ``RecordEpisodeStatistics``, the layout CleanRL's gymnasium-1.x scripts read: at the step
  where envs finish, ``episode`` = ``{"r": (N,) float64 return, "l": (N,) int64 length, "t": (N,) float64 seconds
  since the episode began (rounded to 6 places)}``, each with its ``_r`` / ``_l`` / ``_t`` mask, and ``_episode``
  (N,) bool, zero and ``False`` for the envs that run on. In ``SAME_STEP`` they are inside ``final_info`` (the
  finished envs' step infos), in ``NEXT_STEP`` and ``DISABLED`` at the top level. A partial reset restarts only
  the masked envs' statistics, and a ``NEXT_STEP`` restart step counts in no episode, as the per-env wrapper.
  Over the top-level statistics, gymnasium's vector wrapper refuses to record its own (``episode`` is taken).

:class:`ImaginationSingleEnv` is a ``gymnasium.Env`` over a one-env imagination (for single-env tools and
``gymnasium.utils.env_checker.check_env``; gymnasium 1.4 has no checker for vector envs): the terminal observation
at the end of an episode, then ``reset()``; ``SyncVectorEnv`` over such views is the reference of the test above.

``metadata["imagination"]`` is :meth:`ImaginationEnv.describe` (uncertainty kind, lambda, ...); the world model
runs on the imagination's device.
"""

from __future__ import annotations

import time
from typing import Any

import gymnasium
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from mopo.imagination.env import ImaginationEnv

STEP_INFO_KEYS = ("raw_reward", "penalty", "uncertainty")
"""The imagination's per-step extras that every step's infos carry (float32)."""


def observation_space(env: ImaginationEnv) -> spaces.Box:
    """The Box of one env's observation: the range-check bounds where the task observes the state itself (every
    returned state lies in them), else unbounded."""
    low, high = env.state_low.unsqueeze(0), env.state_high.unsqueeze(0)
    if torch.equal(env.task.policy_observation(low), low) and torch.equal(env.task.policy_observation(high), high):
        return spaces.Box(low[0].cpu().numpy(), high[0].cpu().numpy(), dtype=np.float32)
    return spaces.Box(-np.inf, np.inf, (env.task.observation_dim,), np.float32)


def masked_infos(values: dict[str, np.ndarray], mask: np.ndarray) -> dict[str, np.ndarray]:
    """gymnasium's batched infos of the envs in ``mask`` (N,): each (N,) value zeroed outside the mask, with its own
    copy of the mask under ``_key``; empty when no env is masked (``VectorEnv._add_info`` adds nothing then)."""
    if not mask.any():
        return {}
    infos: dict[str, np.ndarray] = {}
    for key, value in values.items():
        infos[key] = np.where(mask, value, np.zeros((), value.dtype))
        infos[f"_{key}"] = mask.copy()
    return infos


def object_rows(rows: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(N,) object array holding row i of ``rows`` (N, O) (a copy) where ``mask`` (N,) is set and ``None``
    elsewhere: ``SyncVectorEnv``'s ``final_obs``."""
    out = np.full(len(mask), None, dtype=object)
    out[mask] = np.fromiter(rows[mask].copy(), dtype=object, count=int(mask.sum()))
    return out


class EpisodeStatistics:
    """Per-env return, length and start time of the running episodes, as gymnasium's per-env
    ``RecordEpisodeStatistics`` keeps them for each sub-env of a ``SyncVectorEnv``.

    Args:
        num_envs: N.
    """

    def __init__(self, num_envs: int) -> None:
        self.returns = np.zeros(num_envs, dtype=np.float64)
        self.lengths = np.zeros(num_envs, dtype=np.int64)
        self.starts = np.full(num_envs, time.perf_counter())

    def restart(self, mask: np.ndarray) -> None:
        """The envs in ``mask`` (N,) begin an episode (the wrapper's ``reset``)."""
        self.returns[mask], self.lengths[mask], self.starts[mask] = 0.0, 0, time.perf_counter()

    def step(self, rewards: np.ndarray, counted: np.ndarray, done: np.ndarray) -> dict[str, np.ndarray]:
        """Adds the step of the envs in ``counted`` (N,); returns the masked ``r``, ``l``, ``t`` of those in ``done``
        (N,) and restarts them (empty when none is done). ``rewards``: (N,) float64."""
        self.returns[counted] += rewards[counted]
        self.lengths[counted] += 1
        now = time.perf_counter()
        finished = masked_infos({"r": self.returns, "l": self.lengths, "t": np.round(now - self.starts, 6)}, done)
        self.restart(done)
        return finished


class ImaginationVectorEnv(VectorEnv):
    """``gymnasium.vector.VectorEnv`` over the N envs of an :class:`ImaginationEnv` (module docstring).

    Args:
        env: The imagined environment; its config's ``num_envs`` is this vector env's.
        autoreset_mode: An ``AutoresetMode`` or its value (``"NextStep"``, ``"SameStep"``, ``"Disabled"``).
        record_episode_statistics: Return each finished episode's ``episode`` statistics (``r``, ``l``, ``t``) and
            the ``_episode`` mask where per-env ``RecordEpisodeStatistics`` wrappers under a ``SyncVectorEnv``
            return them (module docstring): inside ``final_info`` in ``SAME_STEP``, as CleanRL reads them.

    Raises:
        ValueError: For an unknown ``autoreset_mode``.
    """

    def __init__(
        self,
        env: ImaginationEnv,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        record_episode_statistics: bool = False,
    ) -> None:
        try:
            autoreset_mode = AutoresetMode(autoreset_mode)
        except ValueError:
            allowed = [mode.value for mode in AutoresetMode]
            raise ValueError(
                f"ImaginationVectorEnv: autoreset_mode must be one of {allowed}, got {autoreset_mode!r}"
            ) from None
        self.env = env
        self.autoreset_mode = autoreset_mode
        self.num_envs = env.num_envs
        self.single_observation_space = observation_space(env)
        low, high = env.action_low.cpu().numpy(), env.action_high.cpu().numpy()
        self.single_action_space = spaces.Box(low, high, dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.metadata = {"autoreset_mode": autoreset_mode, "render_modes": [], "imagination": env.describe()}
        self._finished = np.zeros(self.num_envs, dtype=bool)
        """Envs whose episode ended at the last step (NEXT_STEP: they restart at the next; DISABLED: they wait for
        a reset_mask). Always False in SAME_STEP."""
        self._observations = self._numpy(env.get_observations()["policy"])
        """The last returned observations (N, O): a partial reset returns them for the envs it leaves alone."""
        self._statistics = EpisodeStatistics(self.num_envs) if record_episode_statistics else None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Restarts every env (or those in ``options["reset_mask"]``) from fresh real histories (module docstring).

        Raises:
            ValueError: For a seed that is not an int, options other than ``reset_mask``, or a mask that is not
                (N,) bool with a ``True``.
        """
        if seed is not None and not isinstance(seed, (int, np.integer)):
            raise ValueError(
                f"ImaginationVectorEnv.reset: seed must be an int or None (one seed for the imagination's "
                f"generators), got {type(seed).__name__}"
            )
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if options:
            raise ValueError(
                f"ImaginationVectorEnv.reset: only the option reset_mask is supported, got {sorted(options)}"
            )
        super().reset(seed=seed)
        if seed is not None:
            self.env.reseed(int(seed))
        if mask is None:
            self.env.reset()
            mask = np.ones(self.num_envs, dtype=bool)
        else:
            mask = self._check_reset_mask(mask)
            self.env.reset(torch.from_numpy(np.flatnonzero(mask)).to(self.env.device))
        self._finished[mask] = False
        self._observations[mask] = self._numpy(self.env.get_observations()["policy"])[mask]
        if self._statistics is not None:
            self._statistics.restart(mask)
        return self._observations.copy(), {}

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Steps every env once. ``actions``: (N, A) -> obs (N, O), rewards, terminations, truncations (N,), infos.

        Raises:
            RuntimeError: In ``DISABLED`` mode, if an env finished and was not reset with ``reset_mask``.
        """
        env, mode = self.env, self.autoreset_mode
        if mode == AutoresetMode.DISABLED and self._finished.any():
            raise RuntimeError(
                f"ImaginationVectorEnv.step: envs {np.flatnonzero(self._finished).tolist()} finished and "
                "autoreset_mode is DISABLED; restart them with reset(options={'reset_mask': mask}) first"
            )
        actions = torch.as_tensor(np.asarray(actions, dtype=np.float32), device=env.device)
        restart = self._finished.copy() if mode == AutoresetMode.NEXT_STEP else np.zeros(self.num_envs, dtype=bool)
        if restart.any():
            restart_ids = torch.from_numpy(np.flatnonzero(restart)).to(env.device)
            restart_starts = env.start_row[restart_ids].cpu().numpy()
        obs, rewards, _, extras = env.step(actions.reshape(self.num_envs, -1))
        observations, rewards = self._numpy(obs["policy"]), self._numpy(rewards).astype(np.float64)
        terminations = self._numpy(extras["terminated"])
        truncations = self._numpy(extras["time_outs"])
        if restart.any():  # NEXT_STEP: these envs only restart, from the history they were reset to
            env.reset(restart_ids, env.windows.rows(restart_starts, env.config.history))
            observations = self._numpy(env.get_observations()["policy"])
            rewards[restart], terminations[restart], truncations[restart] = 0.0, False, False
        step_info = {key: self._numpy(extras[key]) for key in STEP_INFO_KEYS}
        done = terminations | truncations
        reported = ~restart
        infos: dict[str, Any] = {}
        if done.any():
            final = self._numpy(extras["final_observation"])
            if mode == AutoresetMode.SAME_STEP:
                infos.update(final_obs=object_rows(final, done), _final_obs=done.copy())
                infos.update(final_info=masked_infos(step_info, done), _final_info=done.copy())
                reported = ~done  # a finished env's top-level info is its reset info, {}
            else:
                observations[done] = final[done]
        infos.update(masked_infos(step_info, reported))
        if self._statistics is not None:
            self._statistics.restart(restart)  # a NEXT_STEP restart is the sub-env's reset: in no episode
            episode = self._statistics.step(rewards, ~restart, done)
            if episode:
                inside = infos["final_info"] if mode == AutoresetMode.SAME_STEP else infos
                inside.update(episode=episode, _episode=done.copy())
        self._finished = done if mode != AutoresetMode.SAME_STEP else np.zeros(self.num_envs, dtype=bool)
        self._observations = observations
        return observations.copy(), rewards, terminations, truncations, infos

    def _check_reset_mask(self, mask: Any) -> np.ndarray:
        """``mask`` as gymnasium defines ``options["reset_mask"]``: an (N,) bool NumPy array with a True."""
        if not isinstance(mask, np.ndarray) or mask.shape != (self.num_envs,) or mask.dtype != np.bool_:
            got = f"{type(mask).__name__} {getattr(mask, 'shape', '')} {getattr(mask, 'dtype', '')}".strip()
            raise ValueError(
                f"ImaginationVectorEnv.reset: options['reset_mask'] must be a ({self.num_envs},) bool NumPy array, "
                f"got {got}"
            )
        if not mask.any():
            raise ValueError(
                "ImaginationVectorEnv.reset: options['reset_mask'] has no True entry; mask an env to reset"
            )
        return mask.copy()

    @staticmethod
    def _numpy(tensor: torch.Tensor) -> np.ndarray:
        """A NumPy copy (never a view of the imagination's buffers)."""
        return tensor.detach().cpu().numpy().copy()


class ImaginationSingleEnv(gymnasium.Env):
    """``gymnasium.Env`` over a one-env :class:`ImaginationEnv`: ``step`` returns the terminal observation when an
    episode ends and must then be followed by ``reset()``. Infos are ``raw_reward``, ``penalty`` and
    ``uncertainty`` (NumPy float32 scalars).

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
        self.vector = ImaginationVectorEnv(env, AutoresetMode.DISABLED)
        self.observation_space = self.vector.single_observation_space
        self.action_space = self.vector.single_action_space
        self.metadata = {"render_modes": [], "imagination": env.describe()}
        self._ended = False

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        obs, _ = self.vector.reset(seed=seed, options=options)
        self._ended = False
        return obs[0], {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One step; ``action`` (A,).

        Raises:
            RuntimeError: If the episode ended and ``reset()`` was not called since.
        """
        if self._ended:
            raise RuntimeError("ImaginationSingleEnv.step: the episode ended; call reset() before stepping again")
        obs, rewards, terminations, truncations, infos = self.vector.step(np.asarray(action)[None])
        self._ended = bool(terminations[0] or truncations[0])
        info = {key: infos[key][0] for key in STEP_INFO_KEYS}
        return obs[0], float(rewards[0]), bool(terminations[0]), bool(truncations[0]), info
