"""Ant: gymnasium's ``Ant-v5`` (MuJoCo) as a :class:`~envs.tasks.task.Task` (the paper's ANT dataset), and Ant-27.

The ``ant`` task state is exactly the 105-dim ``Ant-v5`` observation (default arguments), and the policy sees
it unchanged; ``ant27`` is the 27-dim observation without contact forces (:class:`Ant27Task`). Episodes end
when the torso height leaves [0.2, 1.0] m or the state is not finite (``terminate_when_unhealthy=True``, the v5
default) and time out after 1000 steps of dt = 0.05 s (frame_skip 5 x timestep 0.01 s, RK4).
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium
import numpy as np
import torch

from envs.tasks.gym_physics import GymPhysics, gym_reset_noise
from envs.tasks.task import StateLayout, Task

ANT27_SIZES = {
    "torso_height": 1,
    "torso_orientation": 4,
    "joint_pos": 8,
    "torso_lin_vel": 3,
    "torso_ang_vel": 3,
    "joint_vel": 8,
}
ANT27_LAYOUT = StateLayout.from_sizes(ANT27_SIZES)
ANT_LAYOUT = StateLayout.from_sizes({**ANT27_SIZES, "contact_forces": 78})
TORSO_BODY = 1
"""Body id of the torso in Ant-v5's model (gymnasium's ``main_body``)."""


class AntTask(Task):
    """Gymnasium ``Ant-v5`` with its reward and termination as batched torch functions of states.

    State / observation (D = 105), as ``Ant-v5`` returns it:

    | index  | slice             | meaning                                                          | unit   |
    |--------|-------------------|------------------------------------------------------------------|--------|
    | 0      | torso_height      | z of the torso, qpos[2] (qpos[0:2] = x, y are excluded)          | m      |
    | 1-4    | torso_orientation | torso quaternion (w, x, y, z), qpos[3:7]                         | -      |
    | 5-12   | joint_pos         | hinge angles hip_1, ankle_1, ..., hip_4, ankle_4, qpos[7:15]     | rad    |
    | 13-15  | torso_lin_vel     | torso linear velocity x, y, z (world frame), qvel[0:3]           | m/s    |
    | 16-18  | torso_ang_vel     | torso angular velocity, qvel[3:6]                                | rad/s  |
    | 19-26  | joint_vel         | hinge angular velocities, same order as joint_pos, qvel[6:14]    | rad/s  |
    | 27-104 | contact_forces    | cfrc_ext, 13 bodies (torso first) x (torque, force) xyz, in [-1, 1] | N m, N |

    Action (A = 8): hinge torques in [-1, 1], ordered hip_4, angle_4, hip_1, angle_1, hip_2, angle_2,
    hip_3, angle_3 (gymnasium's action table).

    Reward = ``forward + healthy + ctrl + contact`` (terms signed, so they sum to the total):

    - ``healthy``: 1.0 when ``next_state`` is healthy, else 0.0. With ``terminate_when_unhealthy=True``
      (v5 default) this is 1.0 on every step but the terminating one, exactly as gymnasium computes it.
    - ``forward``: torso x-velocity. Gymnasium uses (x_after - x_before) / dt of the torso position, which is
      not in the state. We use the trapezoid ``(vx(state) + vx(next_state)) / 2`` of the torso x-velocity
      (qvel[0]); on random-policy transitions its RMSE to gymnasium's value is 0.07 m/s (correlation 0.992),
      against 0.18 m/s for ``vx(next_state)`` alone (measured with 3,000 random-action steps; see
      tests/envs/test_ant.py). Over a 1000-step episode the summed difference was about 1.5 (out of a
      forward sum of about 10-20 and a healthy sum of 1000).
    - ``ctrl``: ``-0.5 * sum(action**2)`` (exact).
    - ``contact``: ``-5e-4 * sum(clip(contact_forces(next_state), -1, 1)**2)`` (exact: the observation holds
      the clipped forces of bodies 1..13, and the world body's, excluded, are always zero). Clipping again
      keeps imagined, possibly out-of-range forces on the same scale.
    """

    name = "ant"
    state_dim = ANT_LAYOUT.dim
    action_dim = 8
    layout = ANT_LAYOUT
    contact_dim = 0
    has_termination = True
    episode_length = 1000
    dt = 0.05

    env_id = "Ant-v5"
    healthy_z_range = (0.2, 1.0)
    forward_reward_weight = 1.0
    healthy_reward_weight = 1.0
    ctrl_cost_weight = 0.5
    contact_cost_weight = 5e-4
    contact_force_range = (-1.0, 1.0)
    reset_noise_scale = 0.1
    env_options: ClassVar[dict[str, Any]] = {}
    """Keyword arguments of ``gymnasium.make`` beyond the time limit (subclasses change the variant)."""

    def make_env(self, seed: int | None = None) -> gymnasium.Env:
        """``gymnasium.make("Ant-v5", **env_options)`` with its 1000-step time limit; reset once with ``seed``."""
        env = gymnasium.make(self.env_id, max_episode_steps=self.episode_length, **self.env_options)
        if seed is not None:
            env.reset(seed=seed)
            env.action_space.seed(seed)
        return env

    def reward(
        self, state: torch.Tensor, action: torch.Tensor, next_state: torch.Tensor, **extra: Any
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Ant-v5 reward, see the class docstring. Shapes: (N, D), (N, 8), (N, D) -> (N,), terms (N,)."""
        self.check_batch("state", state, self.state_dim)
        self.check_batch("action", action, self.action_dim)
        self.check_batch("next_state", next_state, self.state_dim)
        layout = self.layout
        x_velocity = 0.5 * (state[:, layout.torso_lin_vel][:, 0] + next_state[:, layout.torso_lin_vel][:, 0])
        terms = {
            "forward": self.forward_reward_weight * x_velocity,
            "healthy": self.healthy_reward_weight * self.healthy(next_state).to(next_state.dtype),
            "ctrl": -self.ctrl_cost_weight * action.square().sum(dim=-1),
            **self.contact_terms(next_state),
        }
        return torch.stack(list(terms.values())).sum(dim=0), terms

    def contact_terms(self, next_state: torch.Tensor) -> dict[str, torch.Tensor]:
        """``{"contact": -5e-4 * sum(clip(contact_forces)**2)}`` of ``next_state`` (N, D), each (N,)."""
        contact = next_state[:, self.layout.contact_forces].clamp(*self.contact_force_range)
        return {"contact": -self.contact_cost_weight * contact.square().sum(dim=-1)}

    def healthy(self, state: torch.Tensor) -> torch.Tensor:
        """Gymnasium's ``is_healthy``: qpos and qvel finite and torso z in [0.2, 1.0]. (N, D) -> bool (N,)."""
        self.check_batch("state", state, self.state_dim)
        layout = self.layout
        physical = state[:, : layout.joint_vel.stop]  # qpos (without x, y) and qvel, as state_vector()
        height = state[:, layout.torso_height][:, 0]
        low, high = self.healthy_z_range
        return torch.isfinite(physical).all(dim=-1) & (height >= low) & (height <= high)

    def terminated(self, next_state: torch.Tensor) -> torch.Tensor:
        """Ant-v5 termination (``terminate_when_unhealthy=True``): not healthy. (N, D) -> bool (N,)."""
        return ~self.healthy(next_state)

    def policy_observation(self, state: torch.Tensor, **extra: Any) -> torch.Tensor:
        """The Ant policy sees the full state. (N, D) -> (N, D)."""
        self.check_batch("state", state, self.state_dim)
        return state

    def set_state(self, env: gymnasium.Env, state: np.ndarray) -> None:
        """Sets qpos = [0, 0, state qpos part] and qvel from ``state`` (contact forces are outputs).

        The torso x, y are not in the state and are put at the origin (the dynamics do not depend on them:
        the floor is a 40 m plane). ``env`` must have been reset once (gymnasium's order enforcing).

        Raises:
            ValueError: If ``state`` is not a finite (D,) vector.
        """
        state = np.asarray(state, dtype=np.float64)
        if state.shape != (self.state_dim,) or not np.isfinite(state).all():
            raise ValueError(
                f"{self.name}: set_state needs a finite state of shape ({self.state_dim},), got {state.shape}"
            )
        qpos, qvel = self.physics_from_states(state[None])
        env.unwrapped.set_state(qpos[0], qvel[0])

    def physics_from_states(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """qpos (M, 15) = [0, 0, state qpos part] and qvel (M, 14) of task states (M, D), as :meth:`set_state`.

        Raises:
            ValueError: If ``states`` is not a finite (M, D) array.
        """
        states = np.asarray(states, dtype=np.float64)
        if states.ndim != 2 or states.shape[1] != self.state_dim or not np.isfinite(states).all():
            raise ValueError(f"{self.name}: states must be finite, of shape (M, {self.state_dim}), got {states.shape}")
        layout = self.layout
        position = [states[:, layout.torso_height], states[:, layout.torso_orientation], states[:, layout.joint_pos]]
        qpos = np.concatenate([np.zeros((len(states), 2)), *position], axis=1)
        qvel = np.concatenate(
            [states[:, layout.torso_lin_vel], states[:, layout.torso_ang_vel], states[:, layout.joint_vel]], axis=1
        )
        return qpos, qvel

    def state_from_env(self, env: gymnasium.Env, obs: np.ndarray) -> np.ndarray:
        """The Ant state is the observation itself. Returns a float64 copy (D,)."""
        return np.array(obs, dtype=np.float64)


class Ant27Task(AntTask):
    """``Ant-v5`` with the 27-dim observation of the model-based RL literature (MBPO, MOPO): no contact forces.

    State / observation (D = 27): indices 0-26 of :class:`AntTask`'s table (``include_cfrc_ext_in_observation=False``).
    Action, termination, episode length and the ``forward``, ``healthy`` and ``ctrl`` terms are AntTask's.

    No contact cost, on both sides: gymnasium's Ant-v5 still subtracts ``5e-4 * sum(clip(cfrc_ext)**2)`` when the
    forces are left out of the observation, and that cannot be computed from this state. The simulator is made
    with ``contact_cost_weight=0`` so that its reward is exactly the one the imagination computes (up to the
    forward-velocity approximation) and the reward has no term the state cannot explain. This is also the reward
    the MBPO/MOPO Ant numbers were obtained with: under mujoco-py 2.x, ``cfrc_ext`` read as zero, so Ant-v2's
    contact cost was zero.

    Its simulators can step together (:class:`~envs.sim.batched_gym.BatchedGymStepper`, through the ``gym_*`` methods)
    with gymnasium's own numbers; those of ``ant`` cannot (its contact forces, see :mod:`envs.sim.batched_gym`).
    """

    name = "ant27"
    state_dim = ANT27_LAYOUT.dim
    layout = ANT27_LAYOUT
    contact_cost_weight = 0.0
    env_options: ClassVar[dict[str, Any]] = {"include_cfrc_ext_in_observation": False, "contact_cost_weight": 0.0}

    def contact_terms(self, next_state: torch.Tensor) -> dict[str, torch.Tensor]:
        """No contact term (class docstring)."""
        return {}

    # Batched gymnasium side (NumPy over M envs, gymnasium's order of operations; used by envs.sim.batched_gym)

    def gym_reset_physics(
        self, rng: np.random.Generator, init_qpos: np.ndarray, init_qvel: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Ant-v5's ``reset_model`` draws: qpos (15,), qvel (14,)."""
        return gym_reset_noise(rng, init_qpos, init_qvel, self.reset_noise_scale)

    def gym_states(self, physics: GymPhysics, previous: GymPhysics | None) -> np.ndarray:
        """Ant-v5's observation without contact forces: qpos[2:] and qvel. Shape: (M, 27)."""
        return np.concatenate([physics.qpos[:, 2:], physics.qvel], axis=1)

    def gym_rewards(self, previous: GymPhysics, physics: GymPhysics, actions: np.ndarray) -> np.ndarray:
        """Ant-v5's reward (M,): torso x displacement / dt + healthy - ctrl cost (contact cost weight 0)."""
        x_velocity = (physics.xpos[:, TORSO_BODY, 0] - previous.xpos[:, TORSO_BODY, 0]) / self.dt
        rewards = x_velocity * self.forward_reward_weight + self._gym_healthy(physics) * self.healthy_reward_weight
        # costs = ctrl + contact; the contact cost is 0 * sum(clip(cfrc_ext)**2), exactly 0 for finite forces
        return rewards - self.ctrl_cost_weight * np.sum(np.square(actions), axis=-1)

    def gym_terminated(self, physics: GymPhysics) -> np.ndarray:
        """Ant-v5's ``terminated``: not healthy. Shape: (M,) bool."""
        return ~self._gym_healthy(physics)

    def _gym_healthy(self, physics: GymPhysics) -> np.ndarray:
        """Ant-v5's ``is_healthy``: qpos and qvel finite and torso z within ``healthy_z_range``. (M,) bool."""
        finite = np.isfinite(physics.qpos).all(axis=1) & np.isfinite(physics.qvel).all(axis=1)
        low, high = self.healthy_z_range
        height = physics.qpos[:, 2]
        return finite & (low <= height) & (height <= high)
