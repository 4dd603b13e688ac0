"""ANYmal-D velocity tracking on flat ground as a :class:`~envs.task.Task` (the paper's ANYmal-D data, "Dataset").

A MuJoCo port of Isaac Lab's ``Isaac-Velocity-Flat-Anymal-D-v0``: the robot is ``envs/assets/anymal_d.xml``
(authored from ANYbotics' URDF), the policy runs at 50 Hz on 200 Hz physics (decimation 4), and its actions are
joint position targets ``q* = q_default + 0.5 a`` tracked by a PD law with an 80 N m effort limit at every
physics step. The batched simulator (:class:`~envs.batched_sim.BatchedVecEnv`) steps all envs in C.

PD gains, kp = 300 N m/rad, kd = 6 N m s/rad (Isaac Lab uses a learned actuator net, ANYdrive 3 LSTM, which we
cannot run; its PD alternatives, kp 40 kd 5 and legged_gym's kp 80 kd 2, were tried first). With this URDF's leg
geometry the default pose needs about 35 N m at the knees and 28 N m at the HAA just to stand (the feet are 0.2 m
outboard of the HAA axes and 0.25 m ahead of/behind the knees), so kp = 80 sags 0.35 rad at the knee and the robot
sinks onto its thighs within 3 s of zero actions, and kp = 40 even sooner. kp = 300 holds the default pose within
about 0.1 rad (base at 0.51 m after 5 s, only the feet touching: tests/envs/test_anymal.py); kd = 6 makes the knee
(about 0.03 kg m^2) critically damped and the HFE about 0.4 of critical. The torque saturates at 80 N m for
target errors above 0.27 rad, i.e. |a| > 0.53, as a real ANYdrive saturates.

Commands and per-env quantities that are not in the state (the command, the previous action, the feet air time)
live in an :class:`AnymalContext` that the task creates, resets and advances from (action, contacts) alone, so
that the imagination can carry it exactly as the simulator does (see :class:`~envs.task.Task`).
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import gymnasium
import mujoco
import numpy as np
import torch
from torch import Tensor

from envs.task import StateLayout, Task

LEGS = ("LF", "RF", "LH", "RH")
JOINT_NAMES = tuple(f"{leg}_{joint}" for leg in LEGS for joint in ("HAA", "HFE", "KFE"))
"""The 12 joints in state and action order (Isaac Lab's ANYmal-D order is by leg as well)."""
DEFAULT_JOINT_POS = np.array([0.0, 0.4, -0.8, 0.0, 0.4, -0.8, 0.0, -0.4, 0.8, 0.0, -0.4, 0.8])
"""Isaac Lab's ANYmal-D default pose: HAA 0, front HFE +0.4 / KFE -0.8, hind HFE -0.4 / KFE +0.8 (rad). With
this URDF's axes (HFE and KFE axes all +y in the base frame) it puts the knees between the hips, the ANYmal
X-configuration, with the feet below and slightly outboard of the hips."""
CONTACT_NAMES = tuple(f"{leg}_THIGH" for leg in LEGS) + tuple(f"{leg}_FOOT" for leg in LEGS)
"""The 8 contact flags: 4 thighs then 4 feet; a flag is 1 when the body's net contact force exceeds 1 N."""
CONTACT_SLICES = {"thighs": slice(0, 4), "feet": slice(4, 8)}
"""Named groups of :data:`CONTACT_NAMES`."""

ANYMAL_LAYOUT = StateLayout.from_sizes(
    {
        "base_lin_vel": 3,
        "base_ang_vel": 3,
        "projected_gravity": 3,
        "joint_pos": 12,
        "joint_vel": 12,
        "joint_torque": 12,
    }
)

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
    | 9-20  | joint_pos         | joint angles minus :data:`DEFAULT_JOINT_POS`, :data:`JOINT_NAMES` order | rad |
    | 21-32 | joint_vel         | joint velocities                                               | rad/s |
    | 33-44 | joint_torque      | PD torques applied in the last physics step                    | N m   |

    Action (A = 12): joint position offsets, target = default + 0.5 a, clipped to [-3, 3].
    Contacts (C = 8): :data:`CONTACT_NAMES`. Termination: base contact (net force > 1 N) in the simulator.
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

    def __init__(self) -> None:
        path = resources.files("envs") / "assets" / "anymal_d.xml"
        self.model = mujoco.MjModel.from_xml_path(str(path))
        model = self.model
        self.joint_ids = np.array([model.joint(name).qposadr[0] for name in JOINT_NAMES])
        if not np.array_equal(self.joint_ids, np.arange(7, 19)):
            raise AssertionError(
                f"anymal_d.xml joints are not in JOINT_NAMES order after the free joint: {self.joint_ids}"
            )
        adr = {model.sensor(i).name: int(model.sensor_adr[i]) for i in range(model.nsensor)}
        self._torque_adr = np.array([adr[f"{name}_torque"] for name in JOINT_NAMES])
        self._contact_adr = np.array([adr[f"{name}_contact"] for name in CONTACT_NAMES])
        self._base_contact_adr = adr["base_contact"]
        self._foot_geoms = np.array([model.geom(f"{leg}_FOOT_sphere1").id for leg in LEGS])
        self._scratch = mujoco.MjData(model)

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
        return Path(str(resources.files("envs") / "assets" / "anymal_d.xml"))

    def render_pose(self, states: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
        """qpos (N, 19) of raw states (N, 45): base at x = y = 0, roll and pitch from the projected gravity with yaw
        zero (yaw is not in the state), joints at ``DEFAULT_JOINT_POS`` + the ``joint_pos`` slice; the base at the
        height where the lowest foot of ``reference``'s pose (:meth:`set_state`'s, default ``states``) touches the
        floor."""
        states = np.asarray(states, dtype=np.float64)
        reference = states if reference is None else np.asarray(reference, dtype=np.float64)
        roll, pitch = roll_pitch_from_gravity(states[:, self.layout.projected_gravity])
        qpos = np.zeros((len(states), self.model.nq))
        qpos[:, 2] = self.physics_from_states(reference)[0][:, 2]
        qpos[:, 3:7] = quaternion_from_roll_pitch(roll, pitch)
        qpos[:, 7:19] = DEFAULT_JOINT_POS + states[:, self.layout.joint_pos]
        return qpos

    # ------------------------------------------------------------------------------------------------------
    # Physics side (NumPy, batched over N; used by envs.batched_sim)
    # ------------------------------------------------------------------------------------------------------

    def physics_control(self, actions: np.ndarray) -> np.ndarray:
        """Position targets (N, 12) of the actuators for actions (N, 12)."""
        return DEFAULT_JOINT_POS + self.action_scale * actions

    def physics_states(self, qpos: np.ndarray, qvel: np.ndarray, sensordata: np.ndarray) -> np.ndarray:
        """Task states (N, 45) from qpos (N, 19), qvel (N, 18) and the last physics step's sensors (N, S)."""
        rotation = quat_to_matrix(qpos[:, 3:7])  # body -> world
        to_base = np.swapaxes(rotation, 1, 2)
        lin_vel = np.einsum("nij,nj->ni", to_base, qvel[:, 0:3])
        gravity = -to_base[:, :, 2]
        joint_pos = qpos[:, 7:19] - DEFAULT_JOINT_POS
        torques = sensordata[:, self._torque_adr]
        return np.concatenate([lin_vel, qvel[:, 3:6], gravity, joint_pos, qvel[:, 6:18], torques], axis=1)

    def physics_contacts(self, sensordata: np.ndarray) -> np.ndarray:
        """Contact flags (N, 8) float {0, 1}: net contact force of each body above 1 N."""
        forces = sensordata[:, self._contact_adr[:, None] + np.arange(3)]
        return (np.linalg.norm(forces, axis=-1) > self.contact_threshold).astype(np.float64)

    def physics_base_contact(self, sensordata: np.ndarray) -> np.ndarray:
        """Whether the base touches anything with more than 1 N. (N, S) -> bool (N,)."""
        force = sensordata[:, self._base_contact_adr + np.arange(3)]
        return np.linalg.norm(force, axis=-1) > self.contact_threshold

    def physics_reset(self, rng: np.random.Generator, count: int) -> tuple[np.ndarray, np.ndarray]:
        """Isaac Lab's reset events for ``count`` envs (class docstring). Returns qpos (M, 19), qvel (M, 18)."""
        yaw = rng.uniform(-np.pi, np.pi, count)
        qpos = np.zeros((count, self.model.nq))
        qpos[:, 3], qpos[:, 6] = np.cos(yaw / 2), np.sin(yaw / 2)
        qpos[:, 7:19] = DEFAULT_JOINT_POS * rng.uniform(0.5, 1.5, (count, 12))
        qvel = np.zeros((count, self.model.nv))
        qvel[:, 0:6] = rng.uniform(-0.5, 0.5, (count, 6))
        qpos[:, 2] = self._standing_height(qpos)
        return qpos, qvel

    def physics_from_states(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """qpos (N, 19), qvel (N, 18) that reproduce task states (N, 45) (see :meth:`set_state`)."""
        layout = self.layout
        up = -states[:, layout.projected_gravity]
        norm = np.linalg.norm(up, axis=1, keepdims=True)
        up = np.where(norm > 1e-9, up / np.maximum(norm, 1e-9), np.array([0.0, 0.0, 1.0]))  # no gravity: level
        axis = np.cross(up, np.array([0.0, 0.0, 1.0]))  # rotation taking the body's "up" onto the world z
        sin, cos = np.linalg.norm(axis, axis=1), up[:, 2]
        angle = np.arctan2(sin, cos)
        unit = np.where(sin[:, None] > 1e-12, axis / np.maximum(sin, 1e-12)[:, None], np.array([1.0, 0.0, 0.0]))
        qpos = np.zeros((len(states), self.model.nq))
        qpos[:, 3] = np.cos(angle / 2)
        qpos[:, 4:7] = unit * np.sin(angle / 2)[:, None]
        qpos[:, 7:19] = states[:, layout.joint_pos] + DEFAULT_JOINT_POS
        rotation = quat_to_matrix(qpos[:, 3:7])
        qvel = np.zeros((len(states), self.model.nv))
        qvel[:, 0:3] = np.einsum("nij,nj->ni", rotation, states[:, layout.base_lin_vel])
        qvel[:, 3:6] = states[:, layout.base_ang_vel]
        qvel[:, 6:18] = states[:, layout.joint_vel]
        qpos[:, 2] = self._standing_height(qpos)
        return qpos, qvel

    def _standing_height(self, qpos: np.ndarray) -> np.ndarray:
        """Base heights (M,) at which the lowest foot sphere of each pose (M, 19) just touches the floor."""
        data, heights = self._scratch, np.empty(len(qpos))
        radius = self.model.geom_size[self._foot_geoms, 0]
        for i, q in enumerate(qpos):
            data.qpos[:] = q
            data.qpos[2] = 0.0
            mujoco.mj_kinematics(self.model, data)
            heights[i] = -np.min(data.geom_xpos[self._foot_geoms, 2] - radius)
        return heights


def quat_to_matrix(quat: np.ndarray) -> np.ndarray:
    """Rotation matrices (N, 3, 3) of unit quaternions (N, 4) in MuJoCo's (w, x, y, z) order."""
    w, x, y, z = quat[:, 0], quat[:, 1], quat[:, 2], quat[:, 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
        ],
        axis=1,
    )


def roll_pitch_from_gravity(gravity: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Roll and pitch (ZYX Euler, radians) of a base whose projected gravity is ``gravity`` (N, 3).

    With ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (body -> world) the task's projected gravity is ``R^T (0, 0, -1)`` =
    ``(sin pitch, -cos pitch sin roll, -cos pitch cos roll)``, whatever the yaw. The vector is normalized first
    (a predicted one is not unit length); pitch = asin(g_x), roll = atan2(-g_y, -g_z). Returns (N,), (N,).
    """
    gravity = np.asarray(gravity, dtype=np.float64)
    norm = np.linalg.norm(gravity, axis=-1, keepdims=True)
    unit = np.where(norm > 1e-9, gravity / np.maximum(norm, 1e-9), np.array([0.0, 0.0, -1.0]))
    pitch = np.arcsin(np.clip(unit[:, 0], -1.0, 1.0))
    roll = np.arctan2(-unit[:, 1], -unit[:, 2])
    return roll, pitch


def quaternion_from_roll_pitch(roll: np.ndarray, pitch: np.ndarray) -> np.ndarray:
    """MuJoCo (w, x, y, z) quaternions (N, 4) of ``Ry(pitch) Rx(roll)`` (yaw zero)."""
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    return np.stack([cr * cp, sr * cp, cr * sp, -sr * sp], axis=-1)
