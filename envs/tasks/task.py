"""The ``Task`` abstraction: one robot task, its state layout, reward, termination and simulator access.

A task is the single home of everything that must agree between the simulator and the imagination
(DESIGN.md): the state layout as named slices, the batched torch reward and termination, the
policy observation built from a state, and how to put a simulator into a state taken from data. Adding a
new MuJoCo task is one module with a :class:`Task` subclass, declared by name in the entry-point group
``mopo_wm.tasks`` of any installed distribution (this project's built-in tasks are declared the same way)::

    [project.entry-points."mopo_wm.tasks"]
    hopper = "my_package.hopper:HopperTask"

Entry points are loaded lazily: :func:`task_names` lists them without importing any task module, and
:func:`make_task` imports only the one asked for. Tasks defined at run time (tests) use :func:`register_task`.
"""

from __future__ import annotations

import importlib.metadata
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import gymnasium
import numpy as np
import torch

from worldmodel.data.format import DatasetError, DatasetMeta


@dataclass(frozen=True)
class StateLayout:
    """Named, contiguous slices of a flat state vector, defined once per task.

    Fields are read as attributes (``layout.joint_pos`` is a ``slice``) so that code never indexes a
    state with bare numbers. Slices must be contiguous, non-overlapping and cover ``[0, dim)``.
    """

    slices: dict[str, slice]
    """Name -> ``slice(start, stop)`` into the last dimension of a state."""
    dim: int
    """Total state dimension D."""

    def __post_init__(self) -> None:
        position = 0
        for name, part in sorted(self.slices.items(), key=lambda item: item[1].start):
            if part.step not in (None, 1) or part.start != position or part.stop <= part.start:
                raise ValueError(
                    f"StateLayout slice {name!r} = {part} must start at {position} (contiguous, no gaps or overlaps)"
                )
            position = part.stop
        if position != self.dim:
            raise ValueError(f"StateLayout slices cover [0, {position}) but dim is {self.dim}")

    @classmethod
    def from_sizes(cls, sizes: dict[str, int]) -> StateLayout:
        """Builds a layout from ordered ``name -> size`` pairs (slices follow one another)."""
        slices, start = {}, 0
        for name, size in sizes.items():
            slices[name] = slice(start, start + size)
            start += size
        return cls(slices=slices, dim=start)

    def __getattr__(self, name: str) -> slice:
        slices = self.__dict__.get("slices", {})
        if name in slices:
            return slices[name]
        raise AttributeError(f"StateLayout has no slice {name!r}; known slices are {list(slices)}")

    def size(self, name: str) -> int:
        """Number of dims of the slice ``name``."""
        part = getattr(self, name)
        return part.stop - part.start

    def as_ranges(self) -> dict[str, tuple[int, int]]:
        """``name -> (start, stop)``: the JSON-safe form stored in ``DatasetMeta.layout``."""
        return {name: (part.start, part.stop) for name, part in self.slices.items()}


class Task(ABC):
    """One robot task; the same reward and termination serve the simulator and the imagination.

    Class attributes every task sets: ``name``, ``state_dim`` (D), ``action_dim`` (A), ``layout``,
    ``contact_dim`` (C, 0 when absent), ``has_termination``, ``episode_length`` (simulator time-out in steps)
    and ``dt`` (seconds per step); a task whose reward reads a drawn context sets ``drawn_context`` and
    ``drawn_context_terms``.
    """

    name: str
    state_dim: int
    action_dim: int
    layout: StateLayout
    contact_dim: int = 0
    has_termination: bool
    episode_length: int
    dt: float
    drawn_context: str = ""
    """The part of the task context the task draws at random instead of deriving it from the states, actions and
    contacts (ANYmal: the velocity command), which a dataset does not record; empty when there is none."""
    drawn_context_terms: tuple[str, ...] = ()
    """The reward terms that read ``drawn_context``: they cannot be recomputed from a dataset (``mopo
    reward-replay``), every other term can."""

    def make_env(self, seed: int | None = None) -> gymnasium.Env:
        """This task's own gymnasium simulator (with its time limit); ``seed`` seeds its first reset.

        Gymnasium tasks implement it. A task with a batched physics side (ANYmal) has none of its own: its simulators
        come from the stepping layer, as every task's do there (:func:`envs.sim.make.make_env`)."""
        raise NotImplementedError(
            f"task {self.name!r} has no gymnasium env of its own; build its simulator with envs.sim.make.make_env(task)"
        )

    @abstractmethod
    def reward(
        self, state: torch.Tensor, action: torch.Tensor, next_state: torch.Tensor, **extra: Any
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Reward of transitions, as a total and its named terms (which sum to it), in raw units.

        Args:
            state: Raw states s_t. Shape: (N, D).
            action: Actions a_t. Shape: (N, A).
            next_state: Raw next states s_{t+1}. Shape: (N, D).
            **extra: Task-specific inputs (commands, ...).

        Returns:
            total: Shape: (N,). terms: name -> Shape: (N,), signed so that ``sum(terms) == total``.
        """

    @abstractmethod
    def terminated(self, next_state: torch.Tensor) -> torch.Tensor:
        """Whether each raw state is terminal. ``next_state``: (N, D). Returns bool (N,)."""

    @abstractmethod
    def policy_observation(self, state: torch.Tensor, **extra: Any) -> torch.Tensor:
        """The policy's observation built from raw states (N, D) (plus commands where present); (N, O)."""

    @abstractmethod
    def set_state(self, env: gymnasium.Env, state: np.ndarray) -> None:
        """Puts the simulator ``env`` (from :meth:`make_env`) into the data state ``state`` (D,)."""

    @abstractmethod
    def state_from_env(self, env: gymnasium.Env, obs: np.ndarray) -> np.ndarray:
        """The task state (D,) float64 of ``env`` right after it returned the observation ``obs``."""

    # Per-env context: quantities the reward or the policy observation need that are not in the state (commands,
    # the previous action, feet air times, ...). The task owns them; whoever steps the task (the simulator, the
    # imagination) creates one context, passes it as ``context=`` to reward() and policy_observation(), calls
    # advance_context() after computing the reward of a step and reset_context() for envs that reset. Tasks
    # without such quantities (Ant) keep these defaults: no context.

    def initial_context(
        self, num_envs: int, device: str | torch.device = "cpu", generator: torch.Generator | None = None
    ) -> Any:
        """A fresh context for ``num_envs`` envs on ``device`` (random draws from ``generator``); None if unused.

        A context is a dataclass whose fields are tensors with N first (as ``envs.tasks.anymal.AnymalContext``): a
        ``train-policy`` checkpoint carries it field by field (:meth:`mopo.imagination.env.ImaginationEnv.state_dict`).
        """
        return None

    def reset_context(
        self,
        context: Any,
        env_ids: torch.Tensor,
        generator: torch.Generator | None = None,
        history_actions: torch.Tensor | None = None,
        history_contacts: torch.Tensor | None = None,
    ) -> None:
        """Resets the envs ``env_ids`` (M,) of ``context`` in place.

        Args:
            history_actions: Raw data actions of the real history each env starts from (imagination and the
                simulator evaluation), ``None`` after a plain simulator reset. Shape: (M, T, A).
            history_contacts: The history's contact flags, where the task has them. Shape: (M, T, C).
        """
        return None

    def advance_context(
        self,
        context: Any,
        action: torch.Tensor,
        contacts: torch.Tensor | None,
        generator: torch.Generator | None = None,
    ) -> None:
        """Moves ``context`` on by one step in place, after the reward: ``action`` (N, A), ``contacts`` (N, C)."""
        return None

    def resample_drawn_context(
        self, context: Any, mask: torch.Tensor, generator: torch.Generator | None = None
    ) -> None:
        """Draws the ``drawn_context`` afresh (ANYmal: a new command and its full resampling time) for the envs where
        ``mask`` (N,) bool is set, in place, without a host synchronisation; the imagination's command resampling
        (``mopo/imagination/events.py``). Only tasks with a ``drawn_context`` implement it.

        Raises:
            NotImplementedError: For a task that draws no context.
        """
        raise NotImplementedError(f"task {self.name!r} draws no context to resample")

    push_dims: tuple[int, ...] = ()
    """State dims that a push perturbs by a velocity offset (ANYmal: the base's planar velocity,
    ``mopo/imagination/events.py``); empty when the task defines no push."""

    def observation_noise(self, device: str | torch.device = "cpu") -> torch.Tensor:
        """Half-width of the uniform noise on each policy-observation dim that the task's own training adds
        (ANYmal: Isaac Lab's); (O,) float32, zeros when it adds none (the default)."""
        return torch.zeros(self.observation_dim, device=device)

    def action_bounds(self, device: str | torch.device = "cpu") -> tuple[torch.Tensor, torch.Tensor]:
        """The action box (low, high), each (A,) float32, read from the simulator's action space."""
        env = self.make_env()  # gymnasium tasks; a batched physics side overrides this
        low = torch.as_tensor(env.action_space.low, dtype=torch.float32, device=device)
        high = torch.as_tensor(env.action_space.high, dtype=torch.float32, device=device)
        env.close()
        return low, high

    def render_model_file(self) -> Path:
        """The MJCF file of the robot that :meth:`render_pose` poses (films of rollouts, ``mopo film``).

        Raises:
            NotImplementedError: For a task whose states cannot be shown as a pose (the default).
        """
        raise NotImplementedError(f"task {self.name!r} cannot be filmed (it does not implement Task.render_pose)")

    def render_pose(self, states: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
        """qpos (N, nq) of :meth:`render_model_file`'s model that shows raw states (N, D) as robot poses.

        Args:
            states: Raw states. Shape: (N, D).
            reference: Raw states (N, D) whose poses set the base heights (so that a prediction and its ground
                truth stand at one height); None: each pose's own.

        Raises:
            NotImplementedError: For a task whose states cannot be shown as a pose (the default).
        """
        raise NotImplementedError(f"task {self.name!r} cannot be filmed (it does not implement Task.render_pose)")

    @property
    def observation_dim(self) -> int:
        """O, the width of :meth:`policy_observation`."""
        state = torch.zeros(1, self.state_dim)
        return int(self.policy_observation(state).shape[-1])

    def check_batch(self, name: str, tensor: torch.Tensor, width: int) -> None:
        """Raises ``ValueError`` naming ``name`` unless ``tensor`` has shape (N, width)."""
        if tensor.ndim != 2 or tensor.shape[-1] != width:
            raise ValueError(f"{self.name}: {name} must have shape (N, {width}), got {tuple(tensor.shape)}")


ENTRY_POINT_GROUP = "mopo_wm.tasks"
"""The entry-point group that declares tasks: ``name = "module:TaskClass"``."""

TaskType = TypeVar("TaskType", bound=type[Task])
_REGISTERED: dict[str, type[Task]] = {}
"""Tasks registered at run time with :func:`register_task`."""
_LOADED: dict[str, type[Task]] = {}
"""Entry-point tasks already imported, by name."""


class TaskPluginError(ValueError):
    """A task's entry point could not be loaded or does not name a :class:`Task` subclass of that name."""


def _entry_points() -> dict[str, importlib.metadata.EntryPoint]:
    """Name -> entry point of the group ``mopo_wm.tasks`` (nothing is imported).

    Raises:
        TaskPluginError: If two installed distributions declare one name for different classes.
    """
    points: dict[str, importlib.metadata.EntryPoint] = {}
    for point in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        if point.name in points and points[point.name].value != point.value:
            raise TaskPluginError(
                f"task entry point {point.name!r} (group {ENTRY_POINT_GROUP!r}) is declared twice, as "
                f"{points[point.name].value!r} and {point.value!r}; uninstall or rename one of the plug-ins"
            )
        points[point.name] = point
    return points


def register_task(name: str) -> Callable[[TaskType], TaskType]:
    """Class decorator that registers a :class:`Task` subclass under ``name`` at run time (and sets ``cls.name``).

    Installed tasks are declared as entry points instead (module docstring); this is for tasks defined in a
    running program, such as tests.

    Raises:
        ValueError: If ``name`` is already taken by another class or by another class's entry point.
    """

    def decorate(cls: TaskType) -> TaskType:
        if name in _REGISTERED and _REGISTERED[name] is not cls:
            raise ValueError(f"task name {name!r} is already registered by {_REGISTERED[name].__qualname__}")
        points = _entry_points()
        if name in points and points[name].value == f"{cls.__module__}:{cls.__qualname__}":
            cls.name = name  # the class its own entry point names: the entry point already registers it
            return cls
        if name in points:
            raise ValueError(
                f"task name {name!r} is already registered by the entry point {points[name].value!r} "
                f"(group {ENTRY_POINT_GROUP!r}); pick another name"
            )
        cls.name = name
        _REGISTERED[name] = cls
        return cls

    return decorate


def _load(point: importlib.metadata.EntryPoint) -> type[Task]:
    """Imports the task class of ``point`` once and checks that it is a :class:`Task` subclass of that name.

    Raises:
        TaskPluginError: One line naming the entry point and what went wrong.
    """
    if point.name in _LOADED:
        return _LOADED[point.name]
    where = f"task entry point {point.name!r} = {point.value!r} (group {ENTRY_POINT_GROUP!r})"
    try:
        cls = point.load()
    except Exception as error:  # any import-time failure of a plug-in becomes one line naming it
        raise TaskPluginError(f"{where} failed to load: {type(error).__name__}: {error}") from error
    if not (isinstance(cls, type) and issubclass(cls, Task)):
        raise TaskPluginError(f"{where} must name a subclass of envs.tasks.task.Task, got {cls!r}")
    if getattr(cls, "name", None) != point.name:
        raise TaskPluginError(
            f"{where}: the class's name attribute is {getattr(cls, 'name', None)!r}; set name = {point.name!r}"
        )
    _LOADED[point.name] = cls
    return cls


def task_class(name: str) -> type[Task]:
    """The :class:`Task` subclass of ``name`` (imports its module if it is an entry point not loaded yet).

    Raises:
        ValueError: If no task has that name; the message lists the known names.
        TaskPluginError: If its entry point fails to load.
    """
    if name in _REGISTERED:
        return _REGISTERED[name]
    points = _entry_points()
    if name not in points:
        raise ValueError(
            f"unknown task {name!r}; known tasks are {task_names()} (declare one in the entry-point group "
            f"{ENTRY_POINT_GROUP!r} and reinstall, or register one with @register_task)"
        )
    return _load(points[name])


def make_task(name: str) -> Task:
    """A new instance of the task named ``name`` (see :func:`task_class` for the errors)."""
    return task_class(name)()


def task_names() -> list[str]:
    """Names of all tasks, entry points and run-time registrations, sorted (no task module is imported)."""
    return sorted(set(_entry_points()) | set(_REGISTERED))


def describe_tasks() -> list[dict[str, Any]]:
    """One row per task, sorted by name, for listing (``mopo tasks``); loads every task class.

    Returns:
        Dicts with ``name``, ``class_path`` (``module:QualName``), ``state_dim``, ``action_dim`` and ``source``
        (``"entry point"`` or ``"registered"``).

    Raises:
        TaskPluginError: If an entry point fails to load.
    """
    rows = []
    for name in task_names():
        cls = task_class(name)
        rows.append(
            {
                "name": name,
                "class_path": f"{cls.__module__}:{cls.__qualname__}",
                "state_dim": int(cls.state_dim),
                "action_dim": int(cls.action_dim),
                "source": "registered" if name in _REGISTERED else "entry point",
            }
        )
    return rows


def check_dataset_fits(task: Task | type[Task], meta: DatasetMeta, path: str | Path) -> None:
    """Refuses a dataset that is not ``task``'s: its meta.json must name the task and have its state and action
    dims (a dataset whose meta names a task it does not fit would otherwise train or fail deep inside).

    Args:
        task: The task the dataset is used for (a task class will do: the dims are class attributes).
        meta: The dataset's metadata (``TrajectoryDataset.meta``).
        path: The dataset folder, for the message.

    Raises:
        DatasetError: One line naming the dataset, the task and both sets of dimensions.
    """
    if (meta.task, meta.state_dim, meta.action_dim) != (task.name, task.state_dim, task.action_dim):
        raise DatasetError(
            f"dataset {path}: its meta.json says task {meta.task!r} with state_dim={meta.state_dim}, "
            f"action_dim={meta.action_dim}, but task {task.name!r} has state_dim={task.state_dim}, "
            f"action_dim={task.action_dim}; use a dataset of this task (or fix its meta.json)"
        )
