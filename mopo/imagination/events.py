"""Training events of the imagined environment: command resampling inside episodes, pushes and observation noise.

The reference's imagination (RWM-U's offline policy training, Isaac Lab's flat ANYmal-D task) disturbs what the
policy learns from, so that a gait that only works along the data's own trajectories is harder to find:

- **command resampling**: a new velocity command every ``command_resampling_steps`` (drawn uniformly in
  [low, high] per env and interval); the task's own schedule (ANYmal: every 10 s = 500 steps) never fires inside a
  160-step imagined episode, so without this every episode tracks one command.
- **pushes**: every ``push_interval_steps`` the task's push dims (ANYmal: the base's planar velocity) are offset by
  a uniform draw in ``[-push_velocity, push_velocity]``, in the state the policy observes and in every state the
  model is fed (the member streams too), so the model predicts on from the pushed state.
- **observation noise**: uniform noise of ``observation_noise`` times the task's own half-widths
  (:meth:`~envs.tasks.task.Task.observation_noise`; ANYmal: Isaac Lab's) on the policy's observation; the states, the
  reward and the model see no noise.

All three are training events: every evaluation (:mod:`mopo.evaluation.backends`, :mod:`mopo.policy.selection`) runs the
model undisturbed, as the simulator's evaluation runs MuJoCo (:func:`mopo.imagination.config.without_events`). Each is
off by default; with all off nothing is drawn, so the imagination's other random streams are unchanged. Draws come
from their own generator (seeded ``seed + EVENTS_SEED_OFFSET``), and each step is batched over all N envs with no
host synchronisation. A ``train-policy`` checkpoint carries the countdowns and that generator
(:meth:`ImaginationEvents.state_dict`, inside :meth:`mopo.imagination.env.ImaginationEnv.state_dict`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch
from torch import Tensor

from envs.tasks.task import Task
from worldmodel.base.errors import ConfigError
from worldmodel.base.ranges import bounded, check_ranges
from worldmodel.data.normalizer import Normalizer

EVENTS_SEED_OFFSET = 104729
"""The events' generator is seeded ``seed + EVENTS_SEED_OFFSET``, a stream apart from the imagination's others."""


@dataclass
class EventsConfig:
    """Training events of the imagined environment (``imagination.events.*``; module docstring). All off by
    default; ``configs/anymal/mopo_imagination_reference.yaml`` sets the reference's values."""

    command_resampling_steps: list[int] | None = bounded(None, low=1, none=True)
    """[low, high]: a new command every low..high steps (uniform per env and interval); None keeps the task's own
    schedule. Only for a task that draws a command (ANYmal)."""
    push_interval_steps: list[int] | None = bounded(None, low=1, none=True)
    """[low, high]: a push every low..high steps (uniform per env and interval); None: no pushes."""
    push_velocity: float = bounded(0.5, low=0)
    """Half-width of the uniform offset a push adds to each of the task's push dims (ANYmal: m/s)."""
    observation_noise: float = bounded(0.0, low=0)
    """Scale of the task's own observation noise on the policy's observation (1 = the task's half-widths; 0 off)."""

    def __post_init__(self) -> None:
        check_ranges(self, "imagination.events")
        for name in ("command_resampling_steps", "push_interval_steps"):
            value = getattr(self, name)
            if value is not None and not _is_interval(value):
                raise ConfigError(
                    f"imagination.events.{name}: expected [low, high] with integers 1 <= low <= high, got {value!r}; "
                    "fix the config or set it to null"
                )

    @property
    def active(self) -> bool:
        """Whether any event is on."""
        return bool(self.command_resampling_steps or self.push_interval_steps or self.observation_noise > 0)


def _is_interval(value: object) -> bool:
    return (
        isinstance(value, list)
        and len(value) == 2
        and all(isinstance(v, int) and not isinstance(v, bool) for v in value)
        and 1 <= value[0] <= value[1]
    )


def check_events_fit(config: EventsConfig, task: Task) -> None:
    """Raises ConfigError when an event needs something the task does not define (a command, push dims)."""
    if config.command_resampling_steps and not task.drawn_context:
        raise ConfigError(
            f"imagination.events.command_resampling_steps: task {task.name!r} draws no command to resample; "
            "set it to null"
        )
    if config.push_interval_steps and not task.push_dims:
        raise ConfigError(
            f"imagination.events.push_interval_steps: task {task.name!r} defines no push (Task.push_dims); "
            "set it to null"
        )


class ImaginationEvents:
    """The per-env countdowns and draws of the training events (module docstring).

    Args:
        config: The events.
        task: Gives the push dims, the observation noise and the command resampling.
        num_envs: N.
        normalizer: The world model's normalizer (pushes on the fed, normalized states).
        device: Where the countdowns live.
        seed: The imagination's seed; the events draw from ``seed + EVENTS_SEED_OFFSET``.

    Raises:
        ConfigError: If an event needs something the task lacks (:func:`check_events_fit`).
    """

    def __init__(
        self, config: EventsConfig, task: Task, num_envs: int, normalizer: Normalizer, device: torch.device, seed: int
    ) -> None:
        check_events_fit(config, task)
        self.config, self.task, self.device = config, task, device
        self.active = config.active
        self._generator = torch.Generator(device=device).manual_seed(seed + EVENTS_SEED_OFFSET)
        self._command_left = torch.zeros(num_envs, dtype=torch.long, device=device)
        self._push_left = torch.zeros(num_envs, dtype=torch.long, device=device)
        dims = torch.as_tensor(task.push_dims, dtype=torch.long, device=device)
        self._push_dims = dims
        self._push_std = normalizer.state_std.to(device)[dims] if dims.numel() else dims.float()
        noise = config.observation_noise
        self._noise = task.observation_noise(device) * noise if noise > 0 else None

    def restart(self, env_ids: Tensor) -> None:
        """Fresh countdowns for the envs ``env_ids`` (K,) that start an episode."""
        if self.config.command_resampling_steps:
            self._command_left[env_ids] = self._draw_interval(self.config.command_resampling_steps, env_ids.numel())
        if self.config.push_interval_steps:
            self._push_left[env_ids] = self._draw_interval(self.config.push_interval_steps, env_ids.numel())

    def step(self, state: Tensor, fed: Tensor | None, context: object) -> tuple[Tensor, Tensor | None]:
        """Counts one step for all N envs and fires the events that are due; returns the (possibly pushed) raw
        observed state (N, D) and fed member-stream states (E, N, D) (None with one stream, whose fed state is the
        observed one). The context's commands are resampled in place."""
        if self.config.command_resampling_steps:
            due = self._count_down(self._command_left, self.config.command_resampling_steps)
            self.task.resample_drawn_context(context, due, self._generator)
        if self.config.push_interval_steps:
            due = self._count_down(self._push_left, self.config.push_interval_steps)
            state, fed = self._push(state, fed, due)
        return state, fed

    def observe(self, observation: Tensor) -> Tensor:
        """The policy's observation (N, O) with the configured noise (unchanged when it is off)."""
        if self._noise is None:
            return observation
        draw = torch.rand(observation.shape, device=observation.device, generator=self._generator)
        return observation + (2 * draw - 1) * self._noise

    def state_dict(self) -> dict[str, Tensor]:
        """What moves as the events run, for a checkpoint (:meth:`mopo.imagination.env.ImaginationEnv.state_dict`): the
        per-env countdowns (copies) and the generator's state (a byte tensor). With every event off nothing moves,
        and the state is the untouched countdowns and generator."""
        return {
            "command_left": self._command_left.clone(),
            "push_left": self._push_left.clone(),
            "generator": self._generator.get_state(),
        }

    def load_state_dict(self, state: dict[str, Tensor]) -> None:
        """Continues from a :meth:`state_dict` of events of the same config and N (its tensors may be on another
        device).

        Raises:
            ValueError: If a saved countdown's shape is not this one's.
        """
        for name in ("command_left", "push_left"):
            current, saved = getattr(self, f"_{name}"), state[name]
            if saved.shape != current.shape:
                raise ValueError(
                    f"ImaginationEvents.load_state_dict: the saved {name} has shape {tuple(saved.shape)}, these "
                    f"events' is {tuple(current.shape)}; restore a state of events with the same N"
                )
            current.copy_(saved.to(current.device, current.dtype))
        self._generator.set_state(state["generator"].cpu())

    def describe(self) -> dict[str, object]:
        """What the events are, for every artifact (plain data)."""
        return {**dataclasses.asdict(self.config), "push_dims": list(self.task.push_dims)}

    def _draw_interval(self, interval: list[int], count: int) -> Tensor:
        low, high = interval
        return torch.randint(low, high + 1, (count,), device=self.device, generator=self._generator)

    def _count_down(self, left: Tensor, interval: list[int]) -> Tensor:
        """Decrements ``left`` (N,) in place; the envs that reach 0 are due and get a fresh interval."""
        left.sub_(1)
        due = left <= 0
        left.copy_(torch.where(due, self._draw_interval(interval, len(left)), left))
        return due

    def _push(self, state: Tensor, fed: Tensor | None, due: Tensor) -> tuple[Tensor, Tensor | None]:
        velocity = self.config.push_velocity
        draw = torch.rand(len(due), len(self._push_dims), device=self.device, generator=self._generator)
        offset = (2 * draw - 1) * velocity * due.unsqueeze(-1).to(draw)
        state = state.index_add(1, self._push_dims, offset)
        if fed is not None:  # the same offset, in normalized units, on every member's stream
            fed = fed.index_add(2, self._push_dims, (offset / self._push_std).unsqueeze(0).expand(len(fed), -1, -1))
        return state, fed
