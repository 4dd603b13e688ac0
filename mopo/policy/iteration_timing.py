"""Where the wall-clock time of one PPO iteration goes, timed at the calls rsl-rl's learn loop makes to our objects.

rsl-rl's ``OnPolicyRunner.learn`` runs, per iteration, ``num_steps_per_env`` times: ``alg.act`` -> ``env.step`` ->
its NaN check of the step's outputs and the device moves -> ``alg.process_env_step`` -> its episode bookkeeping;
then ``alg.compute_returns`` and ``alg.update``; then the iteration callbacks, its logger and its checkpoints. Two of
the objects it calls are ours, so they carry the timers and nothing of rsl-rl is patched or reassigned:
:class:`TimedVecEnv` (a :class:`~envs.sim.vec_env.VecEnvWrapper`) times ``step``, and :class:`TimedMopoPPO` (a
:class:`~mopo.policy.runner.MopoPPO`) times ``act``, ``process_env_step`` and the update. :func:`split_iterations`
cuts the recorded intervals into iterations, each from its first ``act`` to the next iteration's first ``act``, and
splits each into the :data:`PARTS`:

=================  =====================================================================================  ==========
part               what                                                                                   measured
=================  =====================================================================================  ==========
env_step           ``env.step`` of the wrapped env: in imagination the world model's step, reward,        timer
                   termination, penalty, resets and the next observation; in the simulator the same on the
                   physics
policy_inference   ``alg.act``: actor and critic forward, the action sample, the transition's fields      timer
rollout_storage    ``alg.process_env_step``: the transition into rsl-rl's ``RolloutStorage``              timer
other_collection   the rest of the rollout: rsl-rl's NaN check and device moves, its episode bookkeeping,  remainder
                   the pass-through wrappers between it and the env (``RolloutStatsVecEnv``)
update             ``compute_returns`` (GAE) and ``update`` (epochs x minibatches): rsl-rl's learn time   timer
logging_other      from the end of the update to the next first ``act``: our per-iteration hooks          remainder
                   (:class:`~mopo.policy.runner.MopoRunner`'s metrics row, finiteness check, evaluations and
                   checkpoints when due) and rsl-rl's own logger
=================  =====================================================================================  ==========

The two remainders make the parts sum to the iteration exactly; a negative remainder would mean overlapping timers
(an internal error, asserted). On CUDA each timer synchronises the device before it reads the clock at either end,
so the kernels a part queued are charged to it and not to whichever later code first waits on the device; the host
synchronisations of the untimed code (rsl-rl's NaN check reads its flags once per rollout, our hooks read the
losses) land in the remainders. The timers' own synchronisations serialise host and device, so an instrumented
iteration is at most as fast as a plain one; on the CPU they do nothing.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Literal

import torch
from rsl_rl.env import VecEnv
from rsl_rl.runners import OnPolicyRunner
from tensordict import TensorDict

from envs.sim.vec_env import VecEnvWrapper
from mopo.policy.runner import MopoPPO, UpdateRecord

Part = Literal["env_step", "policy_inference", "rollout_storage", "other_collection", "update", "logging_other"]
PARTS: tuple[Part, ...] = (
    "env_step",
    "policy_inference",
    "rollout_storage",
    "other_collection",
    "update",
    "logging_other",
)
"""The parts of an iteration, in the order the loop runs them (module docstring)."""
TimedPart = Literal["env_step", "policy_inference", "rollout_storage", "update"]
"""The parts a timer measures; the other two are remainders."""
TIMED_MOPO_PPO = f"{__name__}:TimedMopoPPO"
"""``algorithm.class_name`` of :class:`TimedMopoPPO` for :func:`~envs.collection.ppo.runner_config`."""


@dataclass(frozen=True)
class Interval:
    """One timed call: ``part`` from ``start`` to ``end`` (``time.perf_counter`` seconds)."""

    part: TimedPart
    start: float
    end: float


def synchronize(device: torch.device | str) -> None:
    """Waits for the device's queued kernels (CUDA runs them asynchronously); nothing on the CPU."""
    device = torch.device(device)
    if device.type == "cuda":
        torch.cuda.synchronize(device)


class IntervalLog:
    """The intervals of one timed object, each read after synchronising ``device`` (module docstring)."""

    def __init__(self, device: torch.device | str) -> None:
        self.device = torch.device(device)
        self.intervals: list[Interval] = []

    def now(self) -> float:
        """The clock once the device's queued work is done."""
        synchronize(self.device)
        return time.perf_counter()

    @contextmanager
    def time(self, part: TimedPart) -> Iterator[None]:
        """Records the body's wall-clock interval as ``part``."""
        start = self.now()
        yield
        self.intervals.append(Interval(part, start, self.now()))


class TimedVecEnv(VecEnvWrapper):
    """Passes an rsl-rl ``VecEnv`` through unchanged and records every ``step`` as an ``env_step`` interval."""

    def __init__(self, env: VecEnv) -> None:
        super().__init__(env)
        self.log = IntervalLog(env.device)

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        """The wrapped env's ``step``, timed. ``actions``: Shape (N, A)."""
        with self.log.time("env_step"):
            return self.env.step(actions)


class TimedMopoPPO(MopoPPO):
    """:class:`MopoPPO`, unchanged, that records ``act``, ``process_env_step`` and the update as intervals.

    The update runs from ``compute_returns`` to the end of ``update`` (rsl-rl's learn time); it is closed by the
    first of the update listeners, this class's own, before :class:`~mopo.policy.runner.MopoRunner`'s hooks run.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.log = IntervalLog(self.device)
        self._update_start = 0.0
        self.update_listeners.append(self._update_done)

    def act(self, obs: TensorDict) -> torch.Tensor:
        """MopoPPO's ``act``, timed: ``obs`` ``{"policy": (N, O)}`` -> actions (N, A)."""
        with self.log.time("policy_inference"):
            return super().act(obs)

    def process_env_step(self, *args: Any, **kwargs: Any) -> Any:
        """MopoPPO's ``process_env_step``, timed (its arguments and return as the installed rsl-rl has them)."""
        with self.log.time("rollout_storage"):
            return super().process_env_step(*args, **kwargs)

    def compute_returns(self, obs: TensorDict) -> None:
        """MopoPPO's ``compute_returns``, where the update's interval starts."""
        self._update_start = self.log.now()
        super().compute_returns(obs)

    def _update_done(self, record: UpdateRecord) -> None:
        self.log.intervals.append(Interval("update", self._update_start, self.log.now()))


@dataclass(frozen=True)
class IterationSplit:
    """One PPO iteration's wall-clock seconds by part (:data:`PARTS`); the parts sum to the iteration."""

    seconds: dict[Part, float]
    """Seconds of each part."""

    @property
    def iteration_s(self) -> float:
        """The iteration's seconds, first ``act`` to the next iteration's first ``act``."""
        return sum(self.seconds.values())

    def shares(self) -> dict[Part, float]:
        """Each part's share of the iteration, in percent."""
        return {part: 100 * seconds / self.iteration_s for part, seconds in self.seconds.items()}


def split_iterations(intervals: Iterable[Interval]) -> list[IterationSplit]:
    """The split of every complete iteration in ``intervals`` (module docstring): an iteration starts at the first
    ``policy_inference`` interval after an ``update`` (or the first of all) and ends where the next one starts, so
    the last iteration recorded, which has no successor, is left out.

    Args:
        intervals: The intervals of one run's :class:`TimedVecEnv` and :class:`TimedMopoPPO`, in any order.

    Returns:
        One split per complete iteration, in order.
    """
    ordered = sorted(intervals, key=lambda interval: interval.start)
    iterations: list[list[Interval]] = []
    updated = True
    for interval in ordered:
        if interval.part == "policy_inference" and updated:
            iterations.append([])
            updated = False
        if iterations:
            iterations[-1].append(interval)
        updated = updated or interval.part == "update"
    return [_split(current, following[0].start) for current, following in itertools.pairwise(iterations)]


def _split(intervals: list[Interval], next_start: float) -> IterationSplit:
    updates = [interval for interval in intervals if interval.part == "update"]
    assert len(updates) == 1, f"an iteration holds {len(updates)} updates, expected 1"
    update = updates[0]
    start = intervals[0].start
    timed = {part: 0.0 for part in ("env_step", "policy_inference", "rollout_storage")}
    for interval in intervals:
        if interval.part != "update":
            timed[interval.part] += interval.end - interval.start
    seconds: dict[Part, float] = {
        "env_step": timed["env_step"],
        "policy_inference": timed["policy_inference"],
        "rollout_storage": timed["rollout_storage"],
        "other_collection": update.start - start - sum(timed.values()),
        "update": update.end - update.start,
        "logging_other": next_start - update.end,
    }
    assert min(seconds.values()) >= 0, f"overlapping timers: {seconds}"
    return IterationSplit(seconds)


def mean_split(splits: list[IterationSplit]) -> IterationSplit:
    """The per-part mean of ``splits`` (whose parts then still sum to the mean iteration)."""
    assert splits, "no iteration to average"
    return IterationSplit({part: sum(split.seconds[part] for split in splits) / len(splits) for part in PARTS})


class IterationProfiler:
    """Times the iterations of one :class:`~mopo.policy.runner.MopoRunner`.

    Build the runner on :meth:`wrap_env`'s env with ``algorithm.class_name`` :attr:`algorithm`, hand it to
    :meth:`attach`, train; :meth:`splits` then gives each complete iteration's split. ``mopo.policy.train``'s
    ``train_policy(..., profiler=...)`` does the first three.
    """

    algorithm: str = TIMED_MOPO_PPO
    """The algorithm class the runner must be built with."""

    def __init__(self) -> None:
        self._env: TimedVecEnv | None = None
        self._algorithm: TimedMopoPPO | None = None

    def wrap_env(self, env: VecEnv) -> TimedVecEnv:
        """``env`` behind a :class:`TimedVecEnv` (the one :meth:`splits` reads)."""
        self._env = TimedVecEnv(env)
        return self._env

    def attach(self, runner: OnPolicyRunner) -> None:
        """Reads the runner's algorithm's intervals from now on.

        Raises:
            ValueError: If the runner's algorithm is not a :class:`TimedMopoPPO` or its env was not wrapped here.
        """
        if not isinstance(runner.alg, TimedMopoPPO):
            raise ValueError(
                f"IterationProfiler.attach: the runner's algorithm is {type(runner.alg).__name__}; build it with "
                f"runner_config(config, algorithm=IterationProfiler.algorithm)"
            )
        if self._env is None or runner.env is not self._env:
            raise ValueError("IterationProfiler.attach: build the runner on the env that wrap_env returned")
        self._algorithm = runner.alg

    def splits(self) -> list[IterationSplit]:
        """The split of every complete iteration so far (:func:`split_iterations`).

        Raises:
            ValueError: If no runner was attached.
        """
        if self._env is None or self._algorithm is None:
            raise ValueError("IterationProfiler.splits: wrap the env and attach the runner first")
        return split_iterations([*self._env.log.intervals, *self._algorithm.log.intervals])
