"""ANYmal-D velocity tracking on flat ground as a :class:`~envs.task.Task` (the paper's ANYmal-D data, "Dataset").

A MuJoCo port of Isaac Lab's ``Isaac-Velocity-Flat-Anymal-D-v0``: the robot is ``envs/assets/anymal_d.xml``
(authored from ANYbotics' URDF), the policy runs at 50 Hz on 200 Hz physics (decimation 4), and its actions are
joint position targets ``q* = q_default + 0.5 a`` tracked by a PD law with an 80 N m effort limit at every
physics step. The batched simulator (:class:`~envs.batched_sim.BatchedVecEnv`) steps all envs in C.

The robot, its PD gains, the state layout and the conversions between MuJoCo's qpos/qvel and the task state are
in :mod:`envs.anymal_physics`; this module is the task: reward terms, termination, observation and the task
context.

Commands and per-env quantities that are not in the state (the command, the previous action, the feet air time)
live in an :class:`AnymalContext` that the task creates, resets and advances from (action, contacts) alone, so
that the imagination can carry it exactly as the simulator does (see :class:`~envs.task.Task`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import torch
from torch import Tensor

from envs.anymal_physics import ANYMAL_LAYOUT, CONTACT_SLICES, AnymalPhysics, model_file
from envs.task import Task

REWARD_WEIGHTS = {
    "track_lin_vel_xy_exp": 1.0,
    "track_ang_vel_z_exp": 0.5,
    "lin_vel_z_l2": -2.0,
    "ang_vel_xy_l2": -0.05,
    "dof_torques_l2": -2.5e-5,
    "dof_acc_l2": -2.5e-7,
    "action_rate_l2": -0.01,
    "feet_air_time": 0.5,
    "undesired_contacts": -1.0,
    "flat_orientation_l2": -5.0,
}
"""Isaac Lab's ``AnymalDFlatEnvCfg`` reward weights; each term is weight * value * dt (Isaac Lab's RewardManager)."""


@dataclass
class AnymalContext:
    """Per-env quantities the ANYmal reward and observation need beyond the state (N envs, on one device).

    Attributes:
        command: Velocity command (vx, vy, wz) in the base frame, m/s and rad/s. Shape: (N, 3).
        command_time_left: Seconds until the command is resampled. Shape: (N,).
        previous_action: The action of the previous step (zero after a reset). Shape: (N, 12).
        air_time: Seconds each foot has been without contact (0 while in contact). Shape: (N, 4).
    """

    command: Tensor
    command_time_left: Tensor
    previous_action: Tensor
    air_time: Tensor


def reward_terms(
    state: Tensor,
    action: Tensor,
    next_state: Tensor,
    *,
    command: Tensor,
    previous_action: Tensor,
    contacts: Tensor,
    air_time: Tensor,
    dt: float,
    weights: dict[str, float] = REWARD_WEIGHTS,
) -> dict[str, Tensor]:
    """Isaac Lab's flat ANYmal-D velocity-tracking reward terms, each already weight * value * dt.

    Args:
        state: s_t (N, 45). action: a_t (N, 12). next_state: s_{t+1} (N, 45).
        command: (vx, vy, wz) commanded during the step (N, 3).
        previous_action: a_{t-1} (N, 12).
        contacts: Contact flags of s_{t+1}, thighs then feet, in {0, 1} (or probabilities) (N, 8).
        air_time: Feet air time before the step, seconds (N, 4) (:attr:`AnymalContext.air_time`).
        dt: Policy step in seconds (0.02).
        weights: Term name -> weight.

    Returns:
        Term name -> (N,). ``feet_air_time`` rewards (air time - 0.5 s) of each foot at its first contact after
        a flight, only while the commanded planar speed exceeds 0.1 m/s; ``dof_acc_l2`` uses the finite difference
        of joint velocities over one policy step (Isaac Lab differences over one physics step).
    """
    layout = ANYMAL_LAYOUT
    lin_vel, ang_vel = next_state[:, layout.base_lin_vel], next_state[:, layout.base_ang_vel]
    gravity = next_state[:, layout.projected_gravity]
    joint_acc = (next_state[:, layout.joint_vel] - state[:, layout.joint_vel]) / dt
    feet = contacts[:, CONTACT_SLICES["feet"]]
    first_contact = feet * (air_time > 0).to(feet.dtype)
    moving = (command[:, :2].norm(dim=-1) > 0.1).to(state.dtype)
    values = {
        "track_lin_vel_xy_exp": torch.exp(-(command[:, :2] - lin_vel[:, :2]).square().sum(-1) / 0.25),
        "track_ang_vel_z_exp": torch.exp(-(command[:, 2] - ang_vel[:, 2]).square() / 0.25),
        "lin_vel_z_l2": lin_vel[:, 2].square(),
        "ang_vel_xy_l2": ang_vel[:, :2].square().sum(-1),
        "dof_torques_l2": next_state[:, layout.joint_torque].square().sum(-1),
        "dof_acc_l2": joint_acc.square().sum(-1),
        "action_rate_l2": (action - previous_action).square().sum(-1),
        # Isaac Lab's last_air_time counts the landing step too, hence air_time + dt at the first contact.
        "feet_air_time": ((air_time + dt - 0.5) * first_contact).sum(-1) * moving,
        "undesired_contacts": contacts[:, CONTACT_SLICES["thighs"]].sum(-1),
        "flat_orientation_l2": gravity[:, :2].square().sum(-1),
    }
    return {name: weights[name] * value * dt for name, value in values.items()}


class AnymalTask(Task):
    """ANYmal-D on flat ground tracking a planar velocity command (Isaac Lab's flat ANYmal-D task, in MuJoCo).

    State (D = 45), all in the base frame:

    | index | slice             | meaning                                                        | unit  |
    |-------|-------------------|----------------------------------------------------------------|-------|
    | 0-2   | base_lin_vel      | base linear velocity                                           | m/s   |
    | 3-5   | base_ang_vel      | base angular velocity                                          | rad/s |
    | 6-8   | projected_gravity | unit gravity direction, (0, 0, -1) when level                  | -     |
    | 9-20  | joint_pos         | joint angles minus the default pose                            | rad   |
    | 21-32 | joint_vel         | joint velocities                                               | rad/s |
    | 33-44 | joint_torque      | PD torques applied in the last physics step                    | N m   |

    Joints in :data:`~envs.anymal_physics.JOINT_NAMES` order, default pose
    :data:`~envs.anymal_physics.DEFAULT_JOINT_POS`.
    Action (A = 12): joint position offsets, target = default + 0.5 a, clipped to [-3, 3].
    Contacts (C = 8): :data:`~envs.anymal_physics.CONTACT_NAMES`. Termination: base contact (net force > 1 N) in
    the simulator.
    Policy observation (O = 48): base lin vel, base ang vel, projected gravity, command (3), joint pos rel.,
    joint vel, previous action (no observation noise). Commands: uniform in [-1, 1]^3 (vx, vy, wz), resampled
    every 10 s; 2 % of the draws are zero (standing). Episodes: 20 s = 1000 steps of dt = 0.02 s.
    Resets (Isaac Lab's events): yaw uniform, base velocities uniform in [-0.5, 0.5] (all six), joints at the
    default pose scaled by U(0.5, 1.5), joint velocities 0, base height so that the lowest foot touches.
    Reward: :func:`reward_terms` (their sum).
    """

    name = "anymal"
    state_dim = ANYMAL_LAYOUT.dim
    action_dim = 12
    layout = ANYMAL_LAYOUT
    contact_dim = 8
    has_termination = True
    episode_length = 1000
    decimation = 4
    physics_dt = 0.005
    dt = decimation * physics_dt
    action_scale = 0.5
    action_limit = 3.0
    contact_threshold = 1.0
    command_range = 1.0
    command_resampling_time = 10.0
    standing_fraction = 0.02
    tilt_limit = 1.2
    """Radians of base tilt beyond which :meth:`terminated` calls a state terminal (the state-only proxy)."""
    drawn_context = "the velocity command (drawn at every reset and every 10 s)"
    drawn_context_terms = ("track_lin_vel_xy_exp", "track_ang_vel_z_exp", "feet_air_time")
    """The terms that read the command (``feet_air_time`` only whether it asks to move); previous action and air
    time are derived from the actions and contacts (:meth:`advance_context`)."""

    def __init__(self) -> None:
        self.physics = AnymalPhysics(self.action_scale, self.contact_threshold)
        self.model = self.physics.model

    # ------------------------------------------------------------------------------------------------------
    # Task API (torch, batched; shared by the simulator and the imagination)
    # ------------------------------------------------------------------------------------------------------

    def make_env(self, seed: int | None = None) -> gymnasium.Env:
        """A single simulator (:class:`~envs.batched_sim.BatchedTaskEnv`): observation = the 45-dim state."""
        from envs.batched_sim import BatchedTaskEnv

        return BatchedTaskEnv(self, seed=seed)

    def make_vec_env(self, num_envs: int, seed: int = 0, device: str | torch.device = "cpu", num_threads: int = 1):
        """``num_envs`` simulators stepped in C (:class:`~envs.batched_sim.BatchedVecEnv`)."""
        from envs.batched_sim import BatchedVecEnv

        return BatchedVecEnv(self, num_envs, seed=seed, device=device, num_threads=num_threads)

    def initial_context(
        self, num_envs: int, device: str | torch.device = "cpu", generator: torch.Generator | None = None
    ) -> AnymalContext:
        """A fresh context for ``num_envs`` envs: commands drawn, previous action and air time zero."""
        device = torch.device(device)
        context = AnymalContext(
            command=torch.zeros(num_envs, 3, device=device),
            command_time_left=torch.zeros(num_envs, device=device),
            previous_action=torch.zeros(num_envs, self.action_dim, device=device),
            air_time=torch.zeros(num_envs, 4, device=device),
        )
        self.reset_context(context, torch.arange(num_envs, device=device), generator)
        return context

    def reset_context(
        self,
        context: AnymalContext,
        env_ids: Tensor,
        generator: torch.Generator | None = None,
        history_actions: Tensor | None = None,
        history_contacts: Tensor | None = None,
    ) -> None:
        """Resets the envs ``env_ids`` (M,) in place: new commands, full 10 s until the next resampling.

        Args:
            history_actions: (M, T, 12) data actions of the history; its second-to-last row led to the start
                state and becomes the previous action. Zero when not given (the simulator after a reset).
            history_contacts: (M, T, 8) contact flags of the history's rows; each foot's air time is dt times the
                number of trailing rows without contact. Zero when not given.
        """
        previous_action = None if history_actions is None else history_actions[:, -2]
        foot_contact_history = None if history_contacts is None else history_contacts[..., CONTACT_SLICES["feet"]]
        self._sample_commands(context, env_ids, generator)
        context.command_time_left[env_ids] = self.command_resampling_time
        action = torch.zeros(len(env_ids), self.action_dim, device=context.command.device)
        context.previous_action[env_ids] = action if previous_action is None else previous_action.to(action)
        air = torch.zeros(len(env_ids), 4, device=context.command.device)
        if foot_contact_history is not None:
            in_air = (foot_contact_history <= 0.5).flip(1).to(torch.long)
            air = in_air.cumprod(dim=1).sum(dim=1).to(air) * self.dt
        context.air_time[env_ids] = air

    def advance_context(
        self, context: AnymalContext, action: Tensor, contacts: Tensor, generator: torch.Generator | None = None
    ) -> None:
        """After a step (reward already computed): previous action, feet air time and commands move on, in place.

        Args:
            action: a_t (N, 12). contacts: flags of s_{t+1} (N, 8), thighs then feet.
        """
        context.previous_action.copy_(action)
        in_contact = contacts[:, CONTACT_SLICES["feet"]] > 0.5
        context.air_time.copy_(torch.where(in_contact, torch.zeros_like(context.air_time), context.air_time + self.dt))
        context.command_time_left.sub_(self.dt)
        # Fresh commands are drawn for every env and kept where the old ones expired: no host sync on the step.
        expired = context.command_time_left < 0.5 * self.dt  # robust to float32 round-off
        fresh = self._draw_commands(len(expired), context.command.device, generator)
        context.command.copy_(torch.where(expired.unsqueeze(-1), fresh, context.command))
        context.command_time_left.copy_(
            torch.where(
                expired,
                torch.full_like(context.command_time_left, self.command_resampling_time),
                context.command_time_left,
            )
        )

    def resample_drawn_context(
        self, context: AnymalContext, mask: Tensor, generator: torch.Generator | None = None
    ) -> None:
        """New commands, and the full 10 s until the task's own resampling, for the envs where ``mask`` (N,) is set;
        the others keep theirs (fresh commands are drawn for all N: no host sync)."""
        fresh = self._draw_commands(len(mask), context.command.device, generator)
        context.command.copy_(torch.where(mask.unsqueeze(-1), fresh, context.command))
        full = torch.full_like(context.command_time_left, self.command_resampling_time)
        context.command_time_left.copy_(torch.where(mask, full, context.command_time_left))

    push_dims = (0, 1)
    """A push offsets the base's planar velocity (x, y in the base frame; Isaac Lab's push event offsets x, y in the
    world frame, which differs only by the base's yaw for a level robot)."""

    OBSERVATION_NOISE = (
        ("base_lin_vel", 3, 0.1),
        ("base_ang_vel", 3, 0.2),
        ("projected_gravity", 3, 0.05),
        ("command", 3, 0.0),
        ("joint_pos", 12, 0.01),
        ("joint_vel", 12, 1.5),
        ("previous_action", 12, 0.0),
    )
    """(block, width, half-width) of the uniform observation noise of Isaac Lab's velocity task, per block of the
    48-dim observation in :meth:`policy_observation`'s order."""

    def observation_noise(self, device: str | torch.device = "cpu") -> Tensor:
        """Isaac Lab's uniform noise half-widths (48,) (:attr:`OBSERVATION_NOISE`)."""
        widths = [torch.full((width,), scale) for _, width, scale in self.OBSERVATION_NOISE]
        return torch.cat(widths).to(device)

    def _draw_commands(self, count: int, device: torch.device | str, generator: torch.Generator | None) -> Tensor:
        """``count`` commands (vx, vy, wz) uniform in the command range, ``standing_fraction`` of them zero."""
        draw = torch.rand(count, 3, device=device, generator=generator) * 2 - 1
        standing = torch.rand(count, device=device, generator=generator) < self.standing_fraction
        return torch.where(standing.unsqueeze(-1), torch.zeros_like(draw), draw) * self.command_range

    def _sample_commands(self, context: AnymalContext, env_ids: Tensor, generator: torch.Generator | None) -> None:
        context.command[env_ids] = self._draw_commands(len(env_ids), context.command.device, generator)

    def reward(
        self, state: Tensor, action: Tensor, next_state: Tensor, **extra: Any
    ) -> tuple[Tensor, dict[str, Tensor]]:
        """Sum of :func:`reward_terms`. Keywords: ``context`` (:class:`AnymalContext`, before the step) and
        ``contacts`` (N, 8) of ``next_state``. Shapes: (N, 45), (N, 12), (N, 45) -> (N,), terms (N,).

        Raises:
            ValueError: If ``context`` or ``contacts`` is missing or a shape is wrong.
        """
        self.check_batch("state", state, self.state_dim)
        self.check_batch("action", action, self.action_dim)
        self.check_batch("next_state", next_state, self.state_dim)
        context, contacts = extra.get("context"), extra.get("contacts")
        if not isinstance(context, AnymalContext) or contacts is None:
            raise ValueError("anymal: reward needs context=AnymalContext (task.initial_context) and contacts=(N, 8)")
        self.check_batch("contacts", contacts, self.contact_dim)
        dtype = state.dtype
        terms = reward_terms(
            state,
            action.to(dtype),
            next_state,
            command=context.command.to(dtype),
            previous_action=context.previous_action.to(dtype),
            contacts=contacts.to(dtype),
            air_time=context.air_time.to(dtype),
            dt=self.dt,
        )
        return torch.stack(list(terms.values())).sum(dim=0), terms

    def terminated(self, next_state: Tensor, **extra: Any) -> Tensor:
        """Terminal states. With ``base_contact`` (N,) bool (the simulator), that flag; without it (a state alone,
        as in imagination), the proxy "base tilted beyond :attr:`tilt_limit`" (Isaac Lab's ``bad_orientation``).
        Non-finite states are always terminal. (N, 45) -> bool (N,)."""
        self.check_batch("next_state", next_state, self.state_dim)
        finite = torch.isfinite(next_state).all(dim=-1)
        base_contact = extra.get("base_contact")
        if base_contact is not None:
            return ~finite | base_contact.to(torch.bool)
        gravity_z = next_state[:, self.layout.projected_gravity][:, 2]
        return ~finite | (gravity_z > -float(np.cos(self.tilt_limit)))

    def policy_observation(self, state: Tensor, **extra: Any) -> Tensor:
        """The 48-dim observation; keyword ``context`` (:class:`AnymalContext`) gives command and previous action.

        (N, 45) -> (N, 48). Without a context (e.g. ``observation_dim``) the command and previous action are zero.
        """
        self.check_batch("state", state, self.state_dim)
        layout, context = self.layout, extra.get("context")
        if context is None:
            command, previous = state.new_zeros(len(state), 3), state.new_zeros(len(state), self.action_dim)
        else:
            command, previous = context.command.to(state), context.previous_action.to(state)
        base = state[:, : layout.projected_gravity.stop]
        return torch.cat([base, command, state[:, layout.joint_pos], state[:, layout.joint_vel], previous], dim=-1)

    def set_state(self, env: gymnasium.Env, state: np.ndarray) -> None:
        """Puts the simulator ``env`` into ``state`` (45,): orientation from projected gravity with yaw 0, base
        height so that the lowest foot touches the floor, x = y = 0; the torque part is an output and is recomputed.

        Raises:
            ValueError: If ``state`` is not a finite (45,) vector.
        """
        state = np.asarray(state, dtype=np.float64)
        if state.shape != (self.state_dim,) or not np.isfinite(state).all():
            raise ValueError(f"anymal: set_state needs a finite state of shape ({self.state_dim},), got {state.shape}")
        qpos, qvel = self.physics_from_states(state[None])
        env.unwrapped.set_physics(qpos[0], qvel[0])

    def state_from_env(self, env: gymnasium.Env, obs: np.ndarray) -> np.ndarray:
        """The observation of :class:`~envs.batched_sim.BatchedTaskEnv` is the state. Returns a float64 copy (45,)."""
        return np.array(obs, dtype=np.float64)

    def render_model_file(self) -> Path:
        """``envs/assets/anymal_d.xml``, the robot :meth:`render_pose` poses."""
        return model_file()

    def render_pose(self, states: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
        """qpos (N, 19) of raw states (N, 45): base at x = y = 0, roll and pitch from the projected gravity with yaw
        zero (yaw is not in the state), joints at ``DEFAULT_JOINT_POS`` + the ``joint_pos`` slice; the base at the
        height where the lowest foot of ``reference``'s pose (:meth:`set_state`'s, default ``states``) touches the
        floor."""
        states = np.asarray(states, dtype=np.float64)
        reference = states if reference is None else np.asarray(reference, dtype=np.float64)
        return self.physics.render_qpos(states, reference)

    # ------------------------------------------------------------------------------------------------------
    # Physics side (NumPy, batched over N; used by envs.batched_sim)
    # ------------------------------------------------------------------------------------------------------

    def physics_control(self, actions: np.ndarray) -> np.ndarray:
        """Position targets (N, 12) of the actuators for actions (N, 12) (:meth:`AnymalPhysics.control`)."""
        return self.physics.control(actions)

    def physics_states(self, qpos: np.ndarray, qvel: np.ndarray, sensordata: np.ndarray) -> np.ndarray:
        """Task states (N, 45) from qpos (N, 19), qvel (N, 18) and sensors (N, S) (:meth:`AnymalPhysics.states`)."""
        return self.physics.states(qpos, qvel, sensordata)

    def physics_contacts(self, sensordata: np.ndarray) -> np.ndarray:
        """Contact flags (N, 8) float {0, 1} of sensors (N, S) (:meth:`AnymalPhysics.contacts`)."""
        return self.physics.contacts(sensordata)

    def physics_base_contact(self, sensordata: np.ndarray) -> np.ndarray:
        """Whether the base touches anything. (N, S) -> bool (N,) (:meth:`AnymalPhysics.base_contact`)."""
        return self.physics.base_contact(sensordata)

    def physics_reset(self, rng: np.random.Generator, count: int) -> tuple[np.ndarray, np.ndarray]:
        """Isaac Lab's reset events for ``count`` envs: qpos (M, 19), qvel (M, 18) (:meth:`AnymalPhysics.reset`)."""
        return self.physics.reset(rng, count)

    def physics_from_states(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """qpos (N, 19), qvel (N, 18) that reproduce task states (N, 45) (:meth:`AnymalPhysics.from_states`)."""
        return self.physics.from_states(states)
