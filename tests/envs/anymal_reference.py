"""Isaac Lab's flat ANYmal-D velocity-tracking reward written again in NumPy from MuJoCo's own data, to hold
``envs/anymal.py`` against (``tests/envs/test_task_conformance.py``).

Nothing here reads the task's reward, weights, state layout or state conversions. The terms and weights are Isaac
Lab's ``RewardsCfg`` (``isaaclab_tasks/manager_based/locomotion/velocity/velocity_env_cfg.py``) with the overrides
of ``AnymalDFlatEnvCfg`` (``flat_orientation_l2`` -5.0, ``dof_torques_l2`` -2.5e-5, ``feet_air_time`` 0.5), each
``weight * value * step_dt`` as Isaac Lab's ``RewardManager`` computes it. The values are read from an ``MjData``
put into the simulator's physics state: the base's velocities in its own frame from ``mj_objectVelocity``, gravity
from the base's rotation matrix, the joints by name, and the applied torques and the contact forces from the
MJCF's named sensors (``<joint>_torque``, ``<body>_contact``; MuJoCo computes them in the last physics step).
Where the task's docstring states a departure from Isaac Lab, this follows the stated rule: ``dof_acc_l2`` is the
finite difference of the joint velocities over one policy step, and a contact is the net force at the step's end
above 1 N (not the maximum over the physics-step history).
"""

from __future__ import annotations

import mujoco
import numpy as np

STEP_DT = 0.02
"""Isaac Lab's ``step_dt``: sim dt 0.005 s x decimation 4."""
WEIGHTS = {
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
"""The non-zero terms of Isaac Lab's flat ANYmal-D task and their weights."""
TRACKING_STD = np.sqrt(0.25)
"""``std`` of both tracking terms: ``exp(-error^2 / std^2)``."""
AIR_TIME_THRESHOLD = 0.5
"""``feet_air_time``'s ``threshold`` (s)."""
COMMAND_THRESHOLD = 0.1
"""``feet_air_time`` counts only while the commanded planar speed exceeds this (m/s)."""
CONTACT_THRESHOLD = 1.0
"""``undesired_contacts``' threshold and the contact sensor's ``force_threshold`` (N)."""
LEGS = ("LF", "RF", "LH", "RH")
JOINTS = tuple(f"{leg}_{joint}" for leg in LEGS for joint in ("HAA", "HFE", "KFE"))
FEET = tuple(f"{leg}_FOOT" for leg in LEGS)
"""``feet_air_time``'s bodies ``.*FOOT``."""
THIGHS = tuple(f"{leg}_THIGH" for leg in LEGS)
"""``undesired_contacts``' bodies ``.*THIGH``."""


class ReferenceReward:
    """The reward of one ANYmal-D env, step by step, with Isaac Lab's bookkeeping (feet air time, last action).

    Args:
        model: The simulator's ``MjModel`` (the task's MJCF).
    """

    def __init__(self, model: mujoco.MjModel) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        self.base = model.body("base").id
        self.dofs = np.array([model.joint(name).dofadr[0] for name in JOINTS])
        self.torque = np.array([model.sensor(f"{name}_torque").adr[0] for name in JOINTS])
        self.force = {name: model.sensor(f"{name}_contact").adr[0] for name in (*FEET, *THIGHS)}
        self.reset()

    def reset(self) -> None:
        """An episode starts: the feet have no air time and the last action is zero (Isaac Lab's resets)."""
        self.air_time = np.zeros(len(FEET))
        self.last_action = np.zeros(len(JOINTS))

    def _in_contact(self, sensordata: np.ndarray, bodies: tuple[str, ...]) -> np.ndarray:
        forces = np.stack([sensordata[self.force[name] : self.force[name] + 3] for name in bodies])
        return np.linalg.norm(forces, axis=1) > CONTACT_THRESHOLD

    def step(
        self,
        before: np.ndarray,
        after: np.ndarray,
        sensordata: np.ndarray,
        action: np.ndarray,
        command: np.ndarray,
    ) -> dict[str, float]:
        """The weighted terms of one policy step, then the bookkeeping moves on.

        Args:
            before: The simulator's full physics state (``mjSTATE_FULLPHYSICS``) before the step.
            after: The same after the step.
            sensordata: The sensors of the step's last physics step (nsensordata,).
            action: The applied action (12,).
            command: The velocity command (vx, vy, wz) during the step (3,).
        """
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        mujoco.mj_setState(self.model, self.data, before, spec)
        joint_vel_before = self.data.qvel[self.dofs].copy()
        mujoco.mj_setState(self.model, self.data, after, spec)
        mujoco.mj_forward(self.model, self.data)
        velocity = np.zeros(6)  # (angular, linear) of the base frame, in the base frame
        mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_XBODY, self.base, velocity, 1)
        ang_vel, lin_vel = velocity[:3], velocity[3:]
        gravity = self.data.xmat[self.base].reshape(3, 3).T @ np.array([0.0, 0.0, -1.0])
        joint_acc = (self.data.qvel[self.dofs] - joint_vel_before) / STEP_DT
        feet = self._in_contact(sensordata, FEET)
        first_contact = feet & (self.air_time > 0)
        last_air_time = self.air_time + STEP_DT  # Isaac Lab's last_air_time counts the landing step
        moving = np.linalg.norm(command[:2]) > COMMAND_THRESHOLD
        values = {
            "track_lin_vel_xy_exp": np.exp(-np.sum((command[:2] - lin_vel[:2]) ** 2) / TRACKING_STD**2),
            "track_ang_vel_z_exp": np.exp(-((command[2] - ang_vel[2]) ** 2) / TRACKING_STD**2),
            "lin_vel_z_l2": lin_vel[2] ** 2,
            "ang_vel_xy_l2": np.sum(ang_vel[:2] ** 2),
            "dof_torques_l2": np.sum(sensordata[self.torque] ** 2),
            "dof_acc_l2": np.sum(joint_acc**2),
            "action_rate_l2": np.sum((action - self.last_action) ** 2),
            "feet_air_time": np.sum((last_air_time - AIR_TIME_THRESHOLD) * first_contact) * moving,
            "undesired_contacts": float(np.sum(self._in_contact(sensordata, THIGHS))),
            "flat_orientation_l2": np.sum(gravity[:2] ** 2),
        }
        self.air_time = np.where(feet, 0.0, self.air_time + STEP_DT)
        self.last_action = np.array(action, dtype=np.float64)
        return {name: float(WEIGHTS[name] * value * STEP_DT) for name, value in values.items()}
