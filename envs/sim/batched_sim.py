"""``BatchedSim``: N copies of one MuJoCo model stepped in C, without a Python loop over envs.

Each of the N envs is a full physics state (``mjSTATE_FULLPHYSICS``: time, qpos, qvel, act, ...) held in one
NumPy array; :meth:`BatchedSim.step` hands all N states and their (held) controls to ``mujoco.rollout``, which
runs ``nstep`` physics steps per env on a thread pool of per-thread ``MjData`` and returns the N new states and
the sensor values of the last physics step. Nothing on the step path loops over envs in Python.

Semantics worth knowing (documented once, here):

- Sensor values returned by :meth:`step` are those MuJoCo computed in the last physics step, i.e. from the
  state *before* that last step's integration (MuJoCo computes sensors in ``mj_forward`` at the start of
  ``mj_step``). Actuator forces read this way are exactly the forces applied during the last physics step.
- The constraint solver's warm start is not carried between calls (``mujoco.rollout`` starts every call from
  ``qacc_warmstart = 0``), so a state stepped here and the same state stepped by a Python loop over one
  ``MjData`` agree to solver tolerance, not bit for bit. Results are deterministic for a given input.
- :meth:`forward` evaluates the sensors of given states without stepping (after resets).

On top of it, for a task with a batched physics side (:class:`BatchedPhysicsTask`, e.g. ANYmal):
:class:`BatchedStepper` (N envs, a :class:`~envs.sim.stepping.TaskStepper`), :class:`BatchedVecEnv` (rsl-rl's
``VecEnv`` over it, automatic resets) and :class:`BatchedTaskEnv` (one env as a ``gymnasium.Env`` whose observation
is the task state). All step through :func:`advance`, so one step means the
same in both: actions clipped to ``[-task.action_limit, task.action_limit]``, the task's torch reward with the
context before the step and the contacts of the next state, termination from the simulator's base contact, then
the context advanced.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import gymnasium
import mujoco
import numpy as np
import torch
from mujoco import rollout

from envs.sim.stepping import SimStep, TaskVecEnv
from envs.tasks.task import Task

STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS


class BatchedSim:
    """N envs of ``model``, stepped ``nstep`` physics steps per call with controls held.

    Args:
        model: The MuJoCo model (shared by all envs, not modified).
        num_envs: N (>= 1).
        nstep: Physics steps per :meth:`step` (the decimation; >= 1).
        num_threads: Threads of the rollout pool (>= 1); 1 steps on the calling thread.

    Raises:
        ValueError: If ``num_envs``, ``nstep`` or ``num_threads`` is < 1.
    """

    def __init__(self, model: mujoco.MjModel, num_envs: int, nstep: int, num_threads: int = 1) -> None:
        for name, value in (("num_envs", num_envs), ("nstep", nstep), ("num_threads", num_threads)):
            if value < 1:
                raise ValueError(f"BatchedSim: {name} must be >= 1, got {value}")
        self.model = model
        self.num_envs = num_envs
        self.nstep = nstep
        self.num_threads = num_threads
        self.state_size = mujoco.mj_stateSize(model, STATE_SPEC)
        self._models = [model] * num_envs
        self._datas = [mujoco.MjData(model) for _ in range(num_threads)]
        self._rollout = rollout.Rollout(nthread=num_threads) if num_threads > 1 else None
        self._qpos = self._slice(mujoco.mjtState.mjSTATE_QPOS)
        self._qvel = self._slice(mujoco.mjtState.mjSTATE_QVEL)
        self.states = np.zeros((num_envs, self.state_size))
        """Full physics states. Shape: (N, state_size)."""
        for i in range(num_envs):
            self.states[i] = self._get_state(self._datas[0])
        self.sensordata = np.zeros((num_envs, model.nsensordata))
        """Sensor values of the last :meth:`step` or :meth:`forward`. Shape: (N, nsensordata)."""
        self._out_state = np.zeros((num_envs, nstep, self.state_size))
        self._out_sensor = np.zeros((num_envs, nstep, model.nsensordata))

    def _slice(self, spec: mujoco.mjtState) -> slice:
        start, spec_int = 0, int(STATE_SPEC)
        for bit in range(int(mujoco.mjtState.mjNSTATE)):
            element = 1 << bit
            if not spec_int & element:
                continue
            size = mujoco.mj_stateSize(self.model, element)
            if element == int(spec):
                return slice(start, start + size)
            start += size
        raise AssertionError(f"{spec} is not part of {STATE_SPEC}")

    def _get_state(self, data: mujoco.MjData) -> np.ndarray:
        state = np.empty(self.state_size)
        mujoco.mj_getState(self.model, data, state, STATE_SPEC)
        return state

    @property
    def qpos(self) -> np.ndarray:
        """Generalized positions (a view). Shape: (N, nq)."""
        return self.states[:, self._qpos]

    @property
    def qvel(self) -> np.ndarray:
        """Generalized velocities (a view). Shape: (N, nv)."""
        return self.states[:, self._qvel]

    def set(self, env_ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Sets the qpos (M, nq) and qvel (M, nv) of the envs ``env_ids`` (M,); time and activations reset to 0."""
        self.states[env_ids] = 0.0
        self.states[env_ids, self._qpos] = qpos
        self.states[env_ids, self._qvel] = qvel

    def step(self, ctrl: np.ndarray) -> None:
        """Advances every env ``nstep`` physics steps with ``ctrl`` (N, nu) held; updates states and sensordata."""
        if ctrl.shape != (self.num_envs, self.model.nu):
            raise ValueError(f"BatchedSim.step: ctrl must be ({self.num_envs}, {self.model.nu}), got {ctrl.shape}")
        controls = np.repeat(np.ascontiguousarray(ctrl, dtype=np.float64)[:, None, :], self.nstep, axis=1)
        run = rollout.rollout if self._rollout is None else self._rollout.rollout
        run(
            self._models,
            self._datas,
            self.states,
            controls,
            nstep=self.nstep,
            state=self._out_state,
            sensordata=self._out_sensor,
            skip_checks=True,
        )
        self.states[:] = self._out_state[:, -1]
        self.sensordata[:] = self._out_sensor[:, -1]

    def forward(self, env_ids: np.ndarray, ctrl: np.ndarray) -> None:
        """Evaluates sensors of the envs ``env_ids`` (M,) at their states with controls ``ctrl`` (M, nu)."""
        data = self._datas[0]
        for i, c in zip(env_ids, ctrl, strict=True):
            mujoco.mj_setState(self.model, data, self.states[i], STATE_SPEC)
            data.ctrl[:] = c
            mujoco.mj_forward(self.model, data)
            self.sensordata[i] = data.sensordata

    def close(self) -> None:
        """Shuts the thread pool down."""
        if self._rollout is not None:
            self._rollout.close()
            self._rollout = None


@runtime_checkable
class BatchedPhysicsTask(Protocol):
    """What :class:`BatchedVecEnv` needs of a task beyond :class:`~envs.tasks.task.Task` (see
    ``envs/tasks/anymal.py``)."""

    model: mujoco.MjModel
    decimation: int
    action_limit: float

    def physics_control(self, actions: np.ndarray) -> np.ndarray: ...
    def physics_states(self, qpos: np.ndarray, qvel: np.ndarray, sensordata: np.ndarray) -> np.ndarray: ...
    def physics_contacts(self, sensordata: np.ndarray) -> np.ndarray: ...
    def physics_base_contact(self, sensordata: np.ndarray) -> np.ndarray: ...
    def physics_reset(self, rng: np.random.Generator, count: int) -> tuple[np.ndarray, np.ndarray]: ...


@dataclass(frozen=True)
class StepResult:
    """One step of :func:`advance`, NumPy arrays over the N envs (float64 unless noted)."""

    next_states: np.ndarray
    """(N, D), before any reset."""
    next_contacts: np.ndarray
    """(N, C)."""
    rewards: np.ndarray
    """(N,)."""
    terms: dict[str, np.ndarray]
    """Reward term name -> (N,)."""
    terminated: np.ndarray
    """(N,) bool."""


def advance(
    task: Task, sim: BatchedSim, states: np.ndarray, applied: np.ndarray, context: Any, generator: torch.Generator
) -> StepResult:
    """Steps ``sim`` once with the clipped actions ``applied`` (N, A) from task states ``states`` (N, D); computes
    reward and termination with the task's torch functions and advances ``context`` in place."""
    sim.step(task.physics_control(applied))
    next_states = task.physics_states(sim.qpos, sim.qvel, sim.sensordata)
    next_contacts = task.physics_contacts(sim.sensordata)
    base_contact = torch.from_numpy(task.physics_base_contact(sim.sensordata))
    action = torch.from_numpy(applied)
    contacts = torch.from_numpy(next_contacts)
    reward, terms = task.reward(
        torch.from_numpy(states), action, torch.from_numpy(next_states), context=context, contacts=contacts
    )
    terminated = task.terminated(torch.from_numpy(next_states), base_contact=base_contact)
    task.advance_context(context, action.to(torch.float32), contacts.to(torch.float32), generator)
    return StepResult(
        next_states=next_states,
        next_contacts=next_contacts,
        rewards=reward.numpy(),
        terms={name: value.numpy() for name, value in terms.items()},
        terminated=terminated.numpy(),
    )


class BatchedStepper:
    """N envs of a :class:`BatchedPhysicsTask` in one :class:`BatchedSim` (a :class:`~envs.sim.stepping.TaskStepper`).

    Every :meth:`step` goes through :func:`advance` for all N envs at once; envs outside ``active`` are stepped too
    (one C call is cheaper than a gather) but keep their state and contacts and report reward 0 and no termination.
    The context lives on the CPU (float32).

    Args:
        task: The task.
        num_envs: N (>= 1).
        seed: Seeds the reset draws (NumPy) and the context's draws (torch, commands).
        num_threads: Threads that step the envs (``mujoco.rollout``'s pool).
    """

    def __init__(self, task: Task, num_envs: int, seed: int = 0, num_threads: int = 1) -> None:
        self.task = task
        self.num_envs = num_envs
        self.sim = BatchedSim(task.model, num_envs, task.decimation, num_threads)
        self.action_low = np.full(task.action_dim, -float(task.action_limit))
        self.action_high = np.full(task.action_dim, float(task.action_limit))
        self._rng = np.random.default_rng(seed)
        self._generator = torch.Generator().manual_seed(seed)
        self.context = task.initial_context(num_envs, "cpu", self._generator)
        self._states = np.zeros((num_envs, task.state_dim))
        self._contacts = np.zeros((num_envs, task.contact_dim))
        self.reset(np.arange(num_envs))

    @property
    def states(self) -> np.ndarray:
        """Current task states (a view). Shape: (N, D) float64."""
        return self._states

    @property
    def contacts(self) -> np.ndarray:
        """Current contact flags (a view). Shape: (N, C) float64."""
        return self._contacts

    def step(self, applied: np.ndarray, active: np.ndarray | None = None) -> SimStep:
        """One :func:`advance` of all envs with clipped actions ``applied`` (N, A); ``active`` (N,) bool or None."""
        result = advance(self.task, self.sim, self._states, applied, self.context, self._generator)
        keep = np.ones(self.num_envs, dtype=bool) if active is None else active
        self._states[keep] = result.next_states[keep]
        self._contacts[keep] = result.next_contacts[keep]
        return SimStep(
            next_states=self._states.copy(),
            rewards=np.where(keep, result.rewards, 0.0),
            terminated=result.terminated & keep,
            time_limit=np.zeros(self.num_envs, dtype=bool),
            contacts=self._contacts.copy(),
            terms=result.terms,
        )

    def reset(self, env_ids: np.ndarray, seeds: list[int] | None = None) -> None:
        """Isaac Lab's reset events (``task.physics_reset``) and fresh contexts for ``env_ids`` (M,). One generator
        serves all envs, so ``seeds`` (M,) reseed it with ``seeds[0]``."""
        if seeds is not None:
            self._rng = np.random.default_rng(seeds[0])
            self._generator.manual_seed(seeds[0])
        qpos, qvel = self.task.physics_reset(self._rng, len(env_ids))
        self._set_physics(env_ids, qpos, qvel)
        self._states[env_ids] = self.task.physics_states(qpos, qvel, self.sim.sensordata[env_ids])
        self.task.reset_context(self.context, torch.as_tensor(env_ids), self._generator)

    def set_states(self, env_ids: np.ndarray, states: np.ndarray) -> None:
        """Puts the envs ``env_ids`` (M,) into task states (M, D) (``task.physics_from_states``, as ``set_state``);
        the stepper's states are the given ones."""
        qpos, qvel = self.task.physics_from_states(np.asarray(states, dtype=np.float64))
        self._set_physics(env_ids, qpos, qvel)
        self._states[env_ids] = states

    def _set_physics(self, env_ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Sets qpos (M, nq), qvel (M, nv); sensors and contacts at the default targets (zero action)."""
        self.sim.set(env_ids, qpos, qvel)
        self.sim.forward(env_ids, self.task.physics_control(np.zeros((len(env_ids), self.task.action_dim))))
        self._contacts[env_ids] = self.task.physics_contacts(self.sim.sensordata[env_ids])

    def close(self) -> None:
        """Shuts the simulator's thread pool down."""
        self.sim.close()


class BatchedVecEnv(TaskVecEnv):
    """``num_envs`` simulators of a :class:`BatchedPhysicsTask` behind rsl-rl's ``VecEnv``, stepped in C.

    A :class:`~envs.sim.stepping.TaskVecEnv` over a :class:`BatchedStepper`: episode semantics and the reported
    :class:`~envs.sim.stepping.Transition` (with contacts) are :mod:`envs.sim.stepping`'s; ``extras["log"]`` also holds
    the batch mean of every reward term as ``/reward/<term>``. Observations are
    ``{"policy": task.policy_observation(state, context=context)}``.

    Args:
        task: The task.
        num_envs: N (>= 1).
        seed: Seeds the reset draws (NumPy) and the context's draws (torch, commands).
        device: Device of the returned tensors.
        num_threads: Threads that step the envs (``mujoco.rollout``'s pool).
    """

    def __init__(
        self, task: Task, num_envs: int, seed: int = 0, device: str | torch.device = "cpu", num_threads: int = 1
    ) -> None:
        if num_envs < 1:
            raise ValueError(f"BatchedVecEnv: num_envs must be >= 1, got {num_envs}")
        cfg = {"task": task.name, "num_envs": num_envs, "seed": seed, "num_threads": num_threads}
        super().__init__(task, BatchedStepper(task, num_envs, seed, num_threads), device, cfg)

    @property
    def context(self) -> Any:
        """The task context of the N envs (CPU; :attr:`BatchedStepper.context`)."""
        return self.stepper.context


class BatchedTaskEnv(gymnasium.Env):
    """One simulator of a :class:`BatchedPhysicsTask` as a ``gymnasium.Env`` (no time limit, no automatic reset).

    Observation: the task state (D,). ``info`` of :meth:`step`: ``contacts`` (C,) of the new state, ``terms`` (the
    reward terms), ``command`` (3,) during the step. The context is :attr:`context` (one env).
    """

    def __init__(self, task: Task, seed: int | None = None) -> None:
        self.task = task
        self.sim = BatchedSim(task.model, 1, task.decimation)
        limit = task.action_limit
        self.action_space = gymnasium.spaces.Box(-limit, limit, (task.action_dim,), dtype=np.float64)
        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (task.state_dim,), dtype=np.float64)
        self._generator = torch.Generator()
        self.context = task.initial_context(1, "cpu", self._generator)
        self.state = np.zeros(task.state_dim)
        self.contacts = np.zeros(task.contact_dim)
        self.reset(seed=seed)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        """Isaac Lab's reset events (``task.physics_reset``) and a fresh context."""
        super().reset(seed=seed)
        if seed is not None:
            self._generator.manual_seed(seed)
            self.action_space.seed(seed)
        qpos, qvel = self.task.physics_reset(self.np_random, 1)
        self.set_physics(qpos[0], qvel[0])
        self.task.reset_context(self.context, torch.zeros(1, dtype=torch.long), self._generator)
        return self.state.copy(), {"contacts": self.contacts.copy()}

    def set_physics(self, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Puts the simulator at ``qpos`` (nq,), ``qvel`` (nv,); sensors at the default targets (zero action)."""
        ids = np.zeros(1, dtype=np.int64)
        self.sim.set(ids, qpos[None], qvel[None])
        self.sim.forward(ids, self.task.physics_control(np.zeros((1, self.task.action_dim))))
        self.state = self.task.physics_states(self.sim.qpos, self.sim.qvel, self.sim.sensordata)[0]
        self.contacts = self.task.physics_contacts(self.sim.sensordata)[0]

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        """One policy step with ``action`` (A,) clipped to the action space."""
        applied = np.clip(np.asarray(action, dtype=np.float64), self.action_space.low, self.action_space.high)
        command = self.context.command[0].numpy().copy()
        result = advance(self.task, self.sim, self.state[None], applied[None], self.context, self._generator)
        self.state, self.contacts = result.next_states[0], result.next_contacts[0]
        terms = {name: float(value[0]) for name, value in result.terms.items()}
        info = {"contacts": self.contacts.copy(), "terms": terms, "command": command}
        return self.state.copy(), float(result.rewards[0]), bool(result.terminated[0]), False, info

    def close(self) -> None:
        """Shuts the simulator down."""
        self.sim.close()
