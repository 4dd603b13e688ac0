"""HalfCheetah: gymnasium's ``HalfCheetah-v5`` (MuJoCo) as a :class:`~envs.tasks.task.Task`.

The state is the 17-dim ``HalfCheetah-v5`` observation plus one dim, the torso's mean x-velocity over the step
that led to it, so that the forward reward is a function of the next state, exactly as gymnasium computes it.
HalfCheetah never terminates; episodes time out after 1000 steps of dt = 0.05 s (frame_skip 5 x 0.01 s).
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
import torch

from envs.tasks.gym_physics import GymPhysics, gym_reset_noise
from envs.tasks.task import StateLayout, Task

HALFCHEETAH_LAYOUT = StateLayout.from_sizes(
    {
        "root_z": 1,
        "root_pitch": 1,
        "joint_pos": 6,
        "root_vel": 3,
        "joint_vel": 6,
        "step_x_velocity": 1,
    }
)
OBSERVATION = slice(0, HALFCHEETAH_LAYOUT.step_x_velocity.start)
"""The 17 dims of gymnasium's observation inside the state."""


class StepVelocityObservation(gymnasium.Wrapper):
    """Appends the step's mean x-velocity to ``HalfCheetah-v5``'s observation (17,) -> (18,).

    After :meth:`step` it is gymnasium's ``info["x_velocity"]`` = (x_after - x_before) / dt; after :meth:`reset`,
    with no step behind it, the root x-velocity qvel[0].
    """

    def __init__(self, env: gymnasium.Env) -> None:
        super().__init__(env)
        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (HALFCHEETAH_LAYOUT.dim,), dtype=np.float64)

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict]:
        obs, info = self.env.reset(**kwargs)
        return np.append(obs, self.env.unwrapped.data.qvel[0]), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        return np.append(obs, info["x_velocity"]), reward, terminated, truncated, info


class HalfCheetahTask(Task):
    """Gymnasium ``HalfCheetah-v5`` with its reward as a batched torch function of states; no termination.

    State (D = 18):

    | index | slice           | meaning                                                               | unit  |
    |-------|-----------------|-----------------------------------------------------------------------|-------|
    | 0     | root_z          | torso height, qpos[1] (qpos[0] = x is excluded, as gymnasium does)     | m     |
    | 1     | root_pitch      | torso angle, qpos[2]                                                  | rad   |
    | 2-7   | joint_pos       | bthigh, bshin, bfoot, fthigh, fshin, ffoot angles, qpos[3:9]          | rad   |
    | 8-10  | root_vel        | torso x-velocity, z-velocity, angular velocity, qvel[0:3]             | m/s, rad/s |
    | 11-16 | joint_vel       | joint angular velocities, same order as joint_pos, qvel[3:9]          | rad/s |
    | 17    | step_x_velocity | (x_after - x_before) / dt of the step into this state (qvel[0] after a reset) | m/s |

    Indices 0-16 are gymnasium's observation, which is what the policy sees. ``step_x_velocity`` is an output
    of the step, like Ant's contact forces: :meth:`set_state` ignores it. It is in the state because the forward
    reward is the whole task and the state velocities approximate it poorly: on random-action steps the trapezoid
    of qvel[0] had RMSE 0.18 m/s to gymnasium's value (correlation 0.96, std of the value 0.64 m/s), qvel[0] of
    the next state alone 0.28 m/s (3,000 steps).

    Action (A = 6): joint torques in [-1, 1], joint_pos order.

    Reward = ``forward + ctrl``: ``forward = step_x_velocity(next_state)`` (weight 1, gymnasium's
    ``reward_forward``), ``ctrl = -0.1 * sum(action**2)`` (gymnasium's ``reward_ctrl``); both exact.

    Its simulators can step together (:class:`~envs.sim.batched_gym.BatchedGymStepper`, through the ``gym_*`` methods)
    with gymnasium's own numbers.
    """

    name = "halfcheetah"
    state_dim = HALFCHEETAH_LAYOUT.dim
    action_dim = 6
    layout = HALFCHEETAH_LAYOUT
    contact_dim = 0
    has_termination = False
    episode_length = 1000
    dt = 0.05

    env_id = "HalfCheetah-v5"
    forward_reward_weight = 1.0
    ctrl_cost_weight = 0.1
    reset_noise_scale = 0.1

    def make_env(self, seed: int | None = None) -> gymnasium.Env:
        """``HalfCheetah-v5`` (1000-step time limit) with the 18-dim state as observation; reset once with ``seed``."""
        env = StepVelocityObservation(gymnasium.make(self.env_id, max_episode_steps=self.episode_length))
        if seed is not None:
            env.reset(seed=seed)
            env.action_space.seed(seed)
        return env

    def reward(
        self, state: torch.Tensor, action: torch.Tensor, next_state: torch.Tensor, **extra: Any
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """HalfCheetah-v5 reward (class docstring). Shapes: (N, 18), (N, 6), (N, 18) -> (N,), terms (N,)."""
        self.check_batch("state", state, self.state_dim)
        self.check_batch("action", action, self.action_dim)
        self.check_batch("next_state", next_state, self.state_dim)
        terms = {
            "forward": self.forward_reward_weight * next_state[:, self.layout.step_x_velocity][:, 0],
            "ctrl": -self.ctrl_cost_weight * action.to(next_state.dtype).square().sum(dim=-1),
        }
        return terms["forward"] + terms["ctrl"], terms

    def terminated(self, next_state: torch.Tensor) -> torch.Tensor:
        """HalfCheetah never terminates: all False. (N, 18) -> bool (N,)."""
        self.check_batch("next_state", next_state, self.state_dim)
        return torch.zeros(len(next_state), dtype=torch.bool, device=next_state.device)

    def policy_observation(self, state: torch.Tensor, **extra: Any) -> torch.Tensor:
        """Gymnasium's 17-dim observation (the state without ``step_x_velocity``). (N, 18) -> (N, 17)."""
        self.check_batch("state", state, self.state_dim)
        return state[:, OBSERVATION]

    def set_state(self, env: gymnasium.Env, state: np.ndarray) -> None:
        """Sets qpos = [0, state qpos part] and qvel from ``state``; ``step_x_velocity`` is an output.

        The torso x is not in the state and is put at 0 (the dynamics do not depend on it). ``env`` must have been
        reset once (gymnasium's order enforcing).

        Raises:
            ValueError: If ``state`` is not a finite (18,) vector.
        """
        state = np.asarray(state, dtype=np.float64)
        if state.shape != (self.state_dim,) or not np.isfinite(state).all():
            raise ValueError(f"halfcheetah: set_state needs a finite state of shape (18,), got {state.shape}")
        qpos, qvel = self.physics_from_states(state[None])
        env.unwrapped.set_state(qpos[0], qvel[0])

    def state_from_env(self, env: gymnasium.Env, obs: np.ndarray) -> np.ndarray:
        """The observation of :meth:`make_env`'s env is the state. Returns a float64 copy (18,)."""
        return np.array(obs, dtype=np.float64)

    def physics_from_states(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """qpos (M, 9) = [0, state qpos part] and qvel (M, 9) of states (M, 18), as :meth:`set_state`.

        Raises:
            ValueError: If ``states`` is not a finite (M, 18) array.
        """
        states = np.asarray(states, dtype=np.float64)
        if states.ndim != 2 or states.shape[1] != self.state_dim or not np.isfinite(states).all():
            raise ValueError(f"halfcheetah: states must be finite, of shape (M, 18), got {states.shape}")
        layout = self.layout
        position = [states[:, layout.root_z], states[:, layout.root_pitch], states[:, layout.joint_pos]]
        qpos = np.concatenate([np.zeros((len(states), 1)), *position], axis=1)
        qvel = np.concatenate([states[:, layout.root_vel], states[:, layout.joint_vel]], axis=1)
        return qpos, qvel

    # Batched gymnasium side (NumPy over M envs, gymnasium's order of operations; used by envs.sim.batched_gym)

    def gym_reset_physics(
        self, rng: np.random.Generator, init_qpos: np.ndarray, init_qvel: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """HalfCheetah-v5's ``reset_model`` draws: qpos (9,), qvel (9,)."""
        return gym_reset_noise(rng, init_qpos, init_qvel, self.reset_noise_scale)

    def gym_states(self, physics: GymPhysics, previous: GymPhysics | None) -> np.ndarray:
        """The state (M, 18) of :meth:`make_env`'s env: qpos[1:], qvel and the step's x-velocity (qvel[0] after a
        reset)."""
        step_x_velocity = physics.qvel[:, :1] if previous is None else self._gym_x_velocity(previous, physics)[:, None]
        return np.concatenate([physics.qpos[:, 1:], physics.qvel, step_x_velocity], axis=1)

    def gym_rewards(self, previous: GymPhysics, physics: GymPhysics, actions: np.ndarray) -> np.ndarray:
        """HalfCheetah-v5's reward (M,): forward - ctrl cost."""
        forward = self.forward_reward_weight * self._gym_x_velocity(previous, physics)
        return forward - self.ctrl_cost_weight * np.sum(np.square(actions), axis=-1)

    def gym_terminated(self, physics: GymPhysics) -> np.ndarray:
        """HalfCheetah never terminates: all False. Shape: (M,) bool."""
        return np.zeros(len(physics.qpos), dtype=bool)

    def _gym_x_velocity(self, previous: GymPhysics, physics: GymPhysics) -> np.ndarray:
        """HalfCheetah-v5's ``x_velocity``: (qpos[0] after - before) / dt. Shape: (M,)."""
        return (physics.qpos[:, 0] - previous.qpos[:, 0]) / self.dt
