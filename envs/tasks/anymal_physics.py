"""The ANYmal-D robot in MuJoCo: its MJCF, the reset poses and the conversions between qpos/qvel and task states.

The robot is ``envs/tasks/assets/anymal_d.xml`` (authored from ANYbotics' URDF); :class:`AnymalPhysics` holds its
``MjModel`` and the sensor addresses, and converts batches of NumPy physics states into the 45-dim task states of
:class:`~envs.tasks.anymal.AnymalTask` and back. The task's ``physics_*`` methods (what
:class:`~envs.sim.batched_sim.BatchedVecEnv` calls) delegate here.

PD gains, kp = 300 N m/rad, kd = 6 N m s/rad (Isaac Lab uses a learned actuator net, ANYdrive 3 LSTM, which we
cannot run; its PD alternatives, kp 40 kd 5 and legged_gym's kp 80 kd 2, were tried first). With this URDF's leg
geometry the default pose needs about 35 N m at the knees and 28 N m at the HAA just to stand (the feet are 0.2 m
outboard of the HAA axes and 0.25 m ahead of/behind the knees), so kp = 80 sags 0.35 rad at the knee and the robot
sinks onto its thighs within 3 s of zero actions, and kp = 40 even sooner. kp = 300 holds the default pose within
about 0.1 rad (base at 0.51 m after 5 s, only the feet touching: tests/envs/test_anymal.py); kd = 6 makes the knee
(about 0.03 kg m^2) critically damped and the HFE about 0.4 of critical. The torque saturates at 80 N m for
target errors above 0.27 rad, i.e. |a| > 0.53, as a real ANYdrive saturates.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import mujoco
import numpy as np

from envs.tasks.task import StateLayout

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
"""The 45-dim task state :meth:`AnymalPhysics.states` reads out of the physics (table in
:class:`~envs.tasks.anymal.AnymalTask`)."""


def model_file() -> Path:
    """``envs/tasks/assets/anymal_d.xml``, the robot's MJCF."""
    return Path(str(resources.files("envs.tasks") / "assets" / "anymal_d.xml"))


class AnymalPhysics:
    """The MJCF model and the batched (N envs) NumPy conversions between its qpos/qvel/sensors and task states.

    Args:
        action_scale: Joint position target = :data:`DEFAULT_JOINT_POS` + ``action_scale`` * action.
        contact_threshold: Net contact force (N) above which a body counts as in contact.

    Raises:
        AssertionError: If the MJCF's joints are not in :data:`JOINT_NAMES` order right after the free joint.
    """

    def __init__(self, action_scale: float, contact_threshold: float) -> None:
        self.action_scale = action_scale
        self.contact_threshold = contact_threshold
        self.model = mujoco.MjModel.from_xml_path(str(model_file()))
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

    def control(self, actions: np.ndarray) -> np.ndarray:
        """Position targets (N, 12) of the actuators for actions (N, 12)."""
        return DEFAULT_JOINT_POS + self.action_scale * actions

    def states(self, qpos: np.ndarray, qvel: np.ndarray, sensordata: np.ndarray) -> np.ndarray:
        """Task states (N, 45) from qpos (N, 19), qvel (N, 18) and the last physics step's sensors (N, S)."""
        rotation = quat_to_matrix(qpos[:, 3:7])  # body -> world
        to_base = np.swapaxes(rotation, 1, 2)
        lin_vel = np.einsum("nij,nj->ni", to_base, qvel[:, 0:3])
        gravity = -to_base[:, :, 2]
        joint_pos = qpos[:, 7:19] - DEFAULT_JOINT_POS
        torques = sensordata[:, self._torque_adr]
        return np.concatenate([lin_vel, qvel[:, 3:6], gravity, joint_pos, qvel[:, 6:18], torques], axis=1)

    def contacts(self, sensordata: np.ndarray) -> np.ndarray:
        """Contact flags (N, 8) float {0, 1}: net contact force of each body above the contact threshold."""
        forces = sensordata[:, self._contact_adr[:, None] + np.arange(3)]
        return (np.linalg.norm(forces, axis=-1) > self.contact_threshold).astype(np.float64)

    def base_contact(self, sensordata: np.ndarray) -> np.ndarray:
        """Whether the base touches anything above the contact threshold. (N, S) -> bool (N,)."""
        force = sensordata[:, self._base_contact_adr + np.arange(3)]
        return np.linalg.norm(force, axis=-1) > self.contact_threshold

    def reset(self, rng: np.random.Generator, count: int) -> tuple[np.ndarray, np.ndarray]:
        """Isaac Lab's reset events for ``count`` envs: yaw uniform, base velocities uniform in [-0.5, 0.5] (all six),
        joints at the default pose scaled by U(0.5, 1.5), joint velocities 0, base height so that the lowest foot
        touches. Returns qpos (M, 19), qvel (M, 18)."""
        yaw = rng.uniform(-np.pi, np.pi, count)
        qpos = np.zeros((count, self.model.nq))
        qpos[:, 3], qpos[:, 6] = np.cos(yaw / 2), np.sin(yaw / 2)
        qpos[:, 7:19] = DEFAULT_JOINT_POS * rng.uniform(0.5, 1.5, (count, 12))
        qvel = np.zeros((count, self.model.nv))
        qvel[:, 0:6] = rng.uniform(-0.5, 0.5, (count, 6))
        qpos[:, 2] = self.standing_height(qpos)
        return qpos, qvel

    def from_states(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """qpos (N, 19), qvel (N, 18) that reproduce task states (N, 45): orientation from the projected gravity
        with yaw 0, base height so that the lowest foot touches the floor, x = y = 0."""
        layout = ANYMAL_LAYOUT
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
        qpos[:, 2] = self.standing_height(qpos)
        return qpos, qvel

    def render_qpos(self, states: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """qpos (N, 19) posing raw states (N, 45) for a picture (:meth:`~envs.tasks.anymal.AnymalTask.render_pose`):
        base
        at x = y = 0 and at the standing height of ``reference`` (N, 45), roll and pitch from the projected gravity,
        yaw zero, joints at :data:`DEFAULT_JOINT_POS` + the ``joint_pos`` slice."""
        roll, pitch = roll_pitch_from_gravity(states[:, ANYMAL_LAYOUT.projected_gravity])
        qpos = np.zeros((len(states), self.model.nq))
        qpos[:, 2] = self.from_states(reference)[0][:, 2]
        qpos[:, 3:7] = quaternion_from_roll_pitch(roll, pitch)
        qpos[:, 7:19] = DEFAULT_JOINT_POS + states[:, ANYMAL_LAYOUT.joint_pos]
        return qpos

    def standing_height(self, qpos: np.ndarray) -> np.ndarray:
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
