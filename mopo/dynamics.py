"""Dynamics backends: one small interface over "something that steps raw states", the simulator or a world model.

The :class:`~mopo.sim_evaluator.SimEvaluator` rolls a policy out on two backends from the same start histories and
compares them. Everything that is not the dynamics (the policy observation, action clipping, the task reward, the
bookkeeping of episode ends) lives in the evaluator and is shared by both sides, so a measured gap is model error.
Running the evaluator with :class:`SimulatorBackend` on both sides is the oracle check: its gap is zero.

A backend speaks raw (de-normalized) task states:

- ``reset(histories) -> state (N, D)``: start every env from the last state of a real history (normalized
  :class:`~worldmodel.data.Batch` of ``(N, history, D)`` rows, as ``WindowData.rows`` returns them); a world model
  is warmed on the history, the simulator is put into the last state (``Task.set_state``);
- ``step(actions (N, A)) -> BackendStep``: the raw next states, which envs terminated (by the backend's own rule;
  the simulator's is ``Task.terminated`` or its own flag, e.g. ANYmal's base contact), the per-step uncertainty
  ``u`` (0 for the simulator) and, for tasks with contact flags, the next states' contacts (the simulator's
  measured ones; the world model's contact head).

The task context (commands, previous action, air time) is not dynamics: the evaluator owns it and draws the same
commands for both backends, so the two sides differ only in the states and contacts the backends return.

After an env terminated, its later steps are meaningless (the simulator freezes it, the imagination resets it);
the evaluator masks them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import torch
from torch import Tensor

from envs import batched_gym
from envs.batched_gym import BatchedGymStepper, BatchedGymTask
from envs.batched_sim import BatchedPhysicsTask, BatchedStepper
from envs.stepping import GymStepper, TaskStepper
from envs.task import Task, check_dataset_fits, task_class
from mopo.imagination import ImaginationEnv
from mopo.imagination_config import ImaginationConfig, without_events
from mopo.penalty import UncertaintyPenalty
from mopo.starts import data_state_bounds
from worldmodel.checkpoint import LoadedWorldModel
from worldmodel.config import from_dict, replace
from worldmodel.data import Batch, DataConfig, WindowData, load_splits
from worldmodel.dataset import TrajectoryDataset
from worldmodel.errors import ConfigError
from worldmodel.normalizer import Normalizer


@dataclass
class BackendStep:
    """One step of N envs.

    Attributes:
        next_state: Raw next states. Shape: (N, D) float32.
        terminated: The next state is terminal (backend's rule). Shape: (N,) bool.
        uncertainty: Uncertainty u of the step (0 for the simulator). Shape: (N,) float32.
        contacts: Contact flags of the next state in {0, 1}, or None for a task without them. Shape: (N, C) float32.
        extras: Backend-specific per-env values, each (N,) (the simulator's native reward, the imagination's end
            cause as an index into :data:`mopo.episodes.END_CAUSES` or -1, ...).
    """

    next_state: Tensor
    terminated: Tensor
    uncertainty: Tensor
    contacts: Tensor | None = None
    extras: dict[str, Tensor] = field(default_factory=dict)


class DynamicsBackend(Protocol):
    """Steps N raw task states (module docstring)."""

    name: str
    num_envs: int

    def reset(self, histories: Batch) -> Tensor:
        """Starts every env from its history's last state; returns it raw, (N, D)."""
        ...

    def step(self, actions: Tensor) -> BackendStep:
        """Applies (N, A) clipped actions."""
        ...

    def close(self) -> None: ...


class SimulatorBackend:
    """N MuJoCo simulators of ``task`` behind a :class:`~envs.stepping.TaskStepper`.

    Batched (``batched=True``, the default where the task has a batched side), all N envs step in one C call; per
    env (``batched=False``, every task), ``task.make_env()`` simulators step in a Python loop
    (:class:`~envs.stepping.GymStepper`). The two give identical numbers (tests/mopo/test_dynamics.py,
    tests/envs/test_batched_gym.py):

    - ANYmal (:class:`~envs.batched_sim.BatchedPhysicsTask`): one ``mujoco.rollout`` call
      (:class:`~envs.batched_sim.BatchedStepper`), which starts every env's step from the same full physics state
      with a zero solver warm start, exactly as the per-env ANYmal simulator (a one-env
      :class:`~envs.batched_sim.BatchedSim`) does;
    - gymnasium tasks with a batched side (:class:`~envs.batched_gym.BatchedGymTask`: ``ant27``, ``halfcheetah``):
      one ``mujoco.batch`` call (:class:`~envs.batched_gym.BatchedGymStepper`), which carries the warm start in the
      state as gymnasium's ``MjData`` does (MuJoCo 4.1 and newer; with an older MuJoCo they step per env).
      ``ant`` (105 dims) has none: its contact forces need
      ``mj_rnePostConstraint`` per env after the step (:mod:`envs.batched_gym`).

    Every :meth:`reset` first resets env i with ``seed + i`` (clearing the simulator's time limit and solver warm
    start, so an evaluation does not depend on earlier ones), then puts it into the history's last state. An env
    that terminated is not stepped again (the batched simulator steps it but discards the result); it keeps its
    terminal state (and its last contacts).

    Termination is ``task.terminated(next_state)`` or the simulator's own ``terminated`` flag (Ant: the same rule;
    ANYmal: the base-contact flag, which a state alone does not show). Contacts are the simulator's (for tasks with
    ``contact_dim > 0``). ``extras["native_reward"]`` (the simulator's own reward) is reported only for tasks
    without a context: a task with one (ANYmal) rewards the simulator's own commands there, not the evaluator's.

    Args:
        task: The task (simulator factory, ``set_state``, ``terminated``).
        num_envs: N.
        normalizer: De-normalizes the histories' last states.
        seed: Reset seed of env 0.
        device: Device of the returned tensors.
        batched: Step all envs in one call; None: where the task has a batched physics side.

    Raises:
        ValueError: If ``num_envs < 1``, or ``batched=True`` for a task without a batched physics side.
    """

    name = "simulator"

    def __init__(
        self,
        task: Task,
        num_envs: int,
        normalizer: Normalizer,
        seed: int = 0,
        device: torch.device | str = "cpu",
        batched: bool | None = None,
    ) -> None:
        if num_envs < 1:
            raise ValueError(f"SimulatorBackend: num_envs must be >= 1, got {num_envs}")
        has_batched = isinstance(task, BatchedPhysicsTask) or (
            isinstance(task, BatchedGymTask) and batched_gym.AVAILABLE
        )
        if batched and not has_batched:
            raise ValueError(
                f"SimulatorBackend: batched=True needs a task with a batched physics side (envs.batched_sim."
                f"BatchedPhysicsTask or envs.batched_gym.BatchedGymTask, e.g. anymal, ant27); {task.name!r} has none, "
                "use batched=False"
            )
        self.task = task
        self.num_envs = num_envs
        self.device = torch.device(device)
        self.normalizer = normalizer.to(self.device)
        self.seed = seed
        self.batched = has_batched if batched is None else batched
        self.stepper: TaskStepper
        if not self.batched:
            self.stepper = GymStepper(task, num_envs, seed)
        elif isinstance(task, BatchedPhysicsTask):
            self.stepper = BatchedStepper(task, num_envs, seed)
        else:
            self.stepper = BatchedGymStepper(task, num_envs, seed)
        self._active = np.zeros(num_envs, dtype=bool)
        self._native_reward = task.initial_context(1, "cpu", torch.Generator().manual_seed(0)) is None

    def reset(self, histories: Batch) -> Tensor:
        """Puts env i into the raw last state of history i. ``histories.states``: (N, history, D) normalized."""
        if histories.states.shape[0] != self.num_envs:
            raise ValueError(
                f"SimulatorBackend.reset: expected {self.num_envs} histories, got {histories.states.shape[0]}"
            )
        start = self.normalizer.denormalize_states(histories.states[:, -1].to(self.device))
        env_ids = np.arange(self.num_envs)
        self.stepper.reset(env_ids, [self.seed + i for i in range(self.num_envs)])
        self.stepper.set_states(env_ids, start.cpu().numpy().astype(np.float64))
        self._active[:] = True
        return start.clone()

    def step(self, actions: Tensor) -> BackendStep:
        """Steps the active simulators with ``actions`` (N, A); ``extras["native_reward"]`` is the simulator's reward
        (tasks without a context only)."""
        result = self.stepper.step(actions.detach().cpu().numpy().astype(np.float64), self._active)
        next_state = torch.as_tensor(result.next_states, dtype=torch.float32, device=self.device)
        terminated = self.task.terminated(next_state) | torch.as_tensor(result.terminated, device=self.device)
        self._active &= ~terminated.cpu().numpy()
        extras = {}
        if self._native_reward:
            extras["native_reward"] = torch.as_tensor(result.rewards, dtype=torch.float32, device=self.device)
        contacts = None
        if self.task.contact_dim:
            contacts = torch.as_tensor(result.contacts, dtype=torch.float32, device=self.device)
        return BackendStep(
            next_state=next_state,
            terminated=terminated,
            uncertainty=torch.zeros(self.num_envs, device=self.device),
            contacts=contacts,
            extras=extras,
        )

    def close(self) -> None:
        self.stepper.close()


class WorldModelBackend:
    """The world model through an :class:`~mopo.imagination.ImaginationEnv` of N envs (same step code as training).

    Reward and penalty of the env are not used (the evaluator computes the task reward itself, with its own
    context, and the penalty with the env's :attr:`ImaginationEnv.penalty`); its next state (range-clamped, before
    any reset), termination (task / learned / out-of-range / non-finite, per its config), uncertainty and
    contact-head flags are. Before every :meth:`reset` the env is
    reseeded, so the drawn heads (and samples) are the same in every evaluation.

    Args:
        config: The imagined environment; ``num_envs`` is replaced by ``num_envs`` and its training events are
            turned off (the evaluation runs the model undisturbed).
        world_model: The loaded world model.
        task: The task.
        windows: Windows whose segments the env draws from after a termination (those steps are masked).
        state_bounds: Raw (low, high) (D,) of the training states for the range check.
        num_envs: N.
        penalty: The penalty resolved on the training split (:func:`~mopo.penalty.resolve_penalty`); None resolves
            it on ``windows``, which must then be the training split.
    """

    name = "world_model"

    def __init__(
        self,
        config: ImaginationConfig,
        world_model: LoadedWorldModel,
        task: Task,
        windows: WindowData,
        state_bounds: tuple[np.ndarray, np.ndarray],
        num_envs: int,
        penalty: UncertaintyPenalty | None = None,
    ) -> None:
        self.config = without_events(replace(config, num_envs=num_envs))
        self.env = ImaginationEnv(self.config, world_model, task, windows, state_bounds, penalty)
        self.num_envs = num_envs
        self.device = self.env.device

    def reset(self, histories: Batch) -> Tensor:
        """Warms the GRU on each history and returns the raw last states (N, D)."""
        self.env.reseed(self.config.seed)
        self.env.reset(histories=histories)
        return self.env.state.clone()

    def step(self, actions: Tensor) -> BackendStep:
        _, _, _, extras = self.env.step(actions.to(self.device))
        return BackendStep(
            next_state=extras["next_state"],
            terminated=extras["terminated"] | extras["rejected"],  # a rejected step ends the rollout either way
            uncertainty=extras["uncertainty"],
            contacts=extras.get("contacts"),
            extras={"raw_reward": extras["raw_reward"], "end_cause": extras["end_cause"]},
        )

    def describe(self) -> dict:
        """The imagined environment's description (config, λ, penalty and u_ref, uncertainty kind, world model)."""
        return self.env.describe()

    def close(self) -> None:
        """Nothing to release (the env holds tensors only)."""


@dataclass
class ImaginationData:
    """The world model's dataset split as imagination and evaluation use it.

    Attributes:
        dataset: The dataset the world model was trained on.
        train: Training windows (imagination starts by default).
        val: Validation windows (held-out evaluation starts).
        state_bounds: Raw (low, high) (D,) of the training states (the imagination's range check).
    """

    dataset: TrajectoryDataset
    train: WindowData
    val: WindowData
    state_bounds: tuple[np.ndarray, np.ndarray]


def load_imagination_data(
    world_model: LoadedWorldModel, device: torch.device | str, data_path: str | None = None
) -> ImaginationData:
    """Opens the world model's dataset with its training split and normalizer (once, shared by train and eval).

    Args:
        world_model: A loaded world model whose training config has a ``data`` section.
        device: Where batches go.
        data_path: The dataset folder, when it moved since training; None or "" uses the training config's.

    Raises:
        ConfigError: If the world model's config has no data section.
        DatasetError: If the dataset is missing, is not of the world model's task (or dimensions), or does not give
            both splits.
    """
    if "data" not in world_model.config:
        raise ConfigError(f"{world_model.path}: the training config has no data section; pass data_path")
    data = dict(world_model.config["data"])
    if data_path:
        data["path"] = str(data_path)
    data_config = from_dict(DataConfig, data, f"{world_model.path}: config.data")
    meta = TrajectoryDataset.open(data_config.path, verify=False).meta
    check_dataset_fits(task_class(world_model.meta.task), meta, data_config.path)
    dataset, _, train, val = load_splits(data_config, device, normalizer=world_model.normalizer)
    return ImaginationData(dataset, train, val, data_state_bounds(dataset, train.segment_ids))
