"""``BatchedGymStepper``: N gymnasium MuJoCo envs of one task stepped in one ``mujoco.batch`` call, with the numbers
gymnasium's own ``env.step`` gives, bit for bit.

A gymnasium MuJoCo env keeps one ``MjData`` and steps it with ``mj_step(model, data, nstep=frame_skip)``; what it
returns is read off that ``MjData`` afterwards. :class:`mujoco.batch.Batch` keeps the full integration state
(``mjSTATE_INTEGRATION``: time, qpos, qvel, controls and the constraint solver's warm start, ...) of each of N
simulations in one array and makes the same ``mj_step`` calls on them in C, so the states equal a Python loop
over N gymnasium envs exactly (tests/envs/test_batched_gym.py). Two things rule out ``mujoco.rollout``
(:class:`~envs.sim.batched_sim.BatchedSim`, ANYmal's batched simulator) here:

- its output states are ``mjSTATE_FULLPHYSICS``, without the warm start, so every call would start the solver
  from a given (``initial_warmstart``) or zero warm start instead of the one the last step left; the states drift
  from gymnasium's (measured on random actions over 50 steps: qvel 5e-7 on HalfCheetah, 1e-10 on Ant);
- its sensors are computed at the start of the last physics step, while gymnasium reads ``data.xpos`` (Ant's
  forward reward) as ``mj_step`` left it: with Ant's RK4 integrator, the kinematics of the last Runge-Kutta stage.
  ``Batch`` copies such derived fields out after every call, as ``mj_step`` left them.

What the task returns (state, native reward, termination) is computed by the task's NumPy functions of the physics
before and after the step (:class:`BatchedGymTask`), in gymnasium's order of operations. Ant with contact forces in
its state (``ant``, D = 105) is not a :class:`BatchedGymTask`: gymnasium fills ``data.cfrc_ext`` with
``mj_rnePostConstraint`` after the step, from the last Runge-Kutta stage's contacts. ``Batch`` does not run it
(``cfrc_ext`` stays zero; MuJoCo computes it inside ``mj_forward`` only for sensors that need it, and then at the
start of a physics step, not from the last stage), no sensor reports ``cfrc_ext``, and the C API's ``mjb_apply``,
which could run ``mj_rnePostConstraint`` per simulation, is not bound in Python. What remains is a Python loop over
the envs (``Batch.get_data`` of a persistent batch, then ``mj_rnePostConstraint``: exact, about 30 us per env).

Resets and time limits are gymnasium's: env i's generator is ``seeding.np_random(seed)`` when reset with a seed
and continues otherwise; a reset is ``mj_resetData``, the task's reset noise and ``mj_forward``; an env times
out after ``task.episode_length`` steps since its reset (gymnasium's ``TimeLimit``; :meth:`set_states` does not
restart the count, as ``set_state`` does not). Resets loop over the reset envs in Python; steps do not.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import mujoco
import numpy as np
from gymnasium.utils import seeding

from envs.sim.stepping import SimStep
from envs.tasks.gym_physics import GymPhysics
from envs.tasks.task import Task

try:  # mujoco.batch is new in MuJoCo 4.1; with an older MuJoCo, gymnasium tasks step one env at a time
    from mujoco import batch
except ImportError:
    batch = None
AVAILABLE = batch is not None
"""Whether this MuJoCo has ``mujoco.batch`` (4.1 and newer), which :class:`BatchedGymStepper` needs."""


@runtime_checkable
class BatchedGymTask(Protocol):
    """What :class:`BatchedGymStepper` needs of a gymnasium task beyond :class:`~envs.tasks.task.Task`: its env's
    outputs as NumPy functions over M envs (see ``envs/tasks/ant.py`` ``Ant27Task``, ``envs/tasks/halfcheetah.py``)."""

    def gym_reset_physics(
        self, rng: np.random.Generator, init_qpos: np.ndarray, init_qvel: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The env's ``reset_model`` draws: qpos (nq,), qvel (nv,) from ``rng`` around ``init_qpos``, ``init_qvel``."""
        ...

    def gym_states(self, physics: GymPhysics, previous: GymPhysics | None) -> np.ndarray:
        """Task states (M, D) after a step from ``previous`` (None: right after a reset)."""
        ...

    def gym_rewards(self, previous: GymPhysics, physics: GymPhysics, actions: np.ndarray) -> np.ndarray:
        """The env's own reward (M,) of the step ``previous`` -> ``physics`` with actions (M, A)."""
        ...

    def gym_terminated(self, physics: GymPhysics) -> np.ndarray:
        """The env's ``terminated`` (M,) bool after a step."""
        ...

    def physics_from_states(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """qpos (M, nq), qvel (M, nv) that ``set_state`` sets for task states (M, D)."""
        ...


class BatchedGymStepper:
    """N envs of a :class:`BatchedGymTask` in one :class:`mujoco.batch.Batch` (a
    :class:`~envs.sim.stepping.TaskStepper`).

    Returns what :class:`~envs.sim.stepping.GymStepper` returns for the same task, seeds and actions, bit for bit
    (module docstring): states, gymnasium's reward, ``terminated`` and the time limit. Envs outside ``active`` are
    not stepped (reward 0, no termination, no time-limit count), as in the per-env loop.

    Args:
        task: The task.
        num_envs: N (>= 1).
        seed: Env i is first reset with ``seed + i``; later resets continue its own generator.
        num_threads: Threads that step the envs (the batch's pool, the caller's thread included; >= 1).

    Raises:
        ValueError: If ``task`` is not a :class:`BatchedGymTask`, or ``num_envs`` or ``num_threads`` is < 1.
    """

    context = None
    contacts = None

    def __init__(self, task: Task, num_envs: int, seed: int = 0, num_threads: int = 1) -> None:
        if not isinstance(task, BatchedGymTask):
            raise ValueError(f"BatchedGymStepper: task {task.name!r} is not an envs.sim.batched_gym.BatchedGymTask")
        for name, value in (("num_envs", num_envs), ("num_threads", num_threads)):
            if value < 1:
                raise ValueError(f"BatchedGymStepper: {name} must be >= 1, got {value}")
        self.task = task
        self.num_envs = num_envs
        env = task.make_env()
        space, mujoco_env = env.action_space, env.unwrapped
        self.action_low = np.asarray(space.low, dtype=np.float64)
        self.action_high = np.asarray(space.high, dtype=np.float64)
        self.frame_skip = mujoco_env.frame_skip
        self._init_qpos = mujoco_env.init_qpos.copy()
        self._init_qvel = mujoco_env.init_qvel.copy()
        self.batch = batch.Batch(mujoco_env.model, num_envs, nthread=num_threads)
        env.close()
        self._qpos, self._qvel = self.batch.bind("qpos"), self.batch.bind("qvel")
        self._ctrl, self._xpos = self.batch.bind("ctrl"), self.batch.bind("xpos")
        self._rngs: list[np.random.Generator | None] = [None] * num_envs
        self._elapsed = np.zeros(num_envs, dtype=np.int64)
        self._states = np.empty((num_envs, task.state_dim), dtype=np.float64)
        self.reset(np.arange(num_envs), [seed + i for i in range(num_envs)])

    @property
    def states(self) -> np.ndarray:
        """Current task states (a view). Shape: (N, D) float64."""
        return self._states

    def _physics(self, env_ids: np.ndarray) -> GymPhysics:
        return GymPhysics(self._qpos[env_ids], self._qvel[env_ids], self._xpos[env_ids])

    def step(self, applied: np.ndarray, active: np.ndarray | None = None) -> SimStep:
        """Steps the envs ``active`` ((N,) bool; None: all) ``frame_skip`` physics steps with actions (N, A) held."""
        ids = np.arange(self.num_envs) if active is None else np.flatnonzero(active)
        rewards = np.zeros(self.num_envs, dtype=np.float64)
        terminated = np.zeros(self.num_envs, dtype=bool)
        time_limit = np.zeros(self.num_envs, dtype=bool)
        if len(ids):
            actions = np.asarray(applied, dtype=np.float64)[ids]
            previous = self._physics(ids)
            self._ctrl[ids] = actions
            self.batch.step(ids, nstep=self.frame_skip)
            physics = self._physics(ids)
            self._states[ids] = self.task.gym_states(physics, previous)
            rewards[ids] = self.task.gym_rewards(previous, physics, actions)
            terminated[ids] = self.task.gym_terminated(physics)
            self._elapsed[ids] += 1
            time_limit[ids] = self._elapsed[ids] >= self.task.episode_length
        return SimStep(self._states.copy(), rewards, terminated, time_limit)

    def reset(self, env_ids: np.ndarray, seeds: list[int] | None = None) -> None:
        """gymnasium's ``env.reset`` (with ``seeds[k]`` for ``env_ids[k]`` where given) of the envs ``env_ids`` (M,)."""
        env_ids = np.asarray(env_ids, dtype=np.int64)
        ordered = np.unique(env_ids)  # the batch takes sorted ids
        self.batch.reset(ordered, stage=mujoco.mjtStage.mjSTAGE_NONE)  # mj_resetData; mj_forward after the draws
        for k, i in enumerate(env_ids):
            if seeds is not None or self._rngs[i] is None:
                self._rngs[i] = seeding.np_random(None if seeds is None else seeds[k])[0]
            self._qpos[i], self._qvel[i] = self.task.gym_reset_physics(self._rngs[i], self._init_qpos, self._init_qvel)
        self.batch.forward(ordered)
        self._elapsed[env_ids] = 0
        self._states[ordered] = self.task.gym_states(self._physics(ordered), None)

    def set_states(self, env_ids: np.ndarray, states: np.ndarray) -> None:
        """Puts the envs ``env_ids`` (M,) into task states (M, D) as ``task.set_state`` does (qpos and qvel, then
        ``mj_forward``; time, controls and warm start are kept); the stepper's states are the given ones."""
        env_ids = np.asarray(env_ids, dtype=np.int64)
        qpos, qvel = self.task.physics_from_states(np.asarray(states, dtype=np.float64))
        self._qpos[env_ids], self._qvel[env_ids] = qpos, qvel
        self.batch.forward(np.unique(env_ids))
        self._states[env_ids] = states

    def close(self) -> None:
        """Nothing to release (the batch, which has no close, is freed with the stepper)."""
