"""How far each autoregressive rollout goes, and the training phases (paper, Method: Adaptive Rollout
Truncation and Warm-Up Strategy; Experimental Setup: Baseline; Appendix Robustness for the scripted replay).

Rollout semantics, shared by every schedule (see :func:`rollout_length`): forecast step ``i = 1, 2, ...`` is
computed (step 1 is the prediction of s_32 from the history), then ``should_stop(i, u_i)`` is asked with
the batch uncertainty of step i (None where the schedule does not need it). ``True`` stops the computation:
steps 1..i contribute to the loss, and no step i+1 is computed (truncation saves compute, it is not
compute-then-mask). Every schedule stops at ``max_steps``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal

from worldmodel.errors import ConfigError
from worldmodel.ranges import bounded, check_ranges

Phase = Literal["warmup_single", "warmup_full", "main"]
TrainingMode = Literal["fixed", "adaptive", "scripted", "rwmu"]


class HorizonSchedule:
    """Decides after each forecast step whether the rollout goes on.

    Attributes:
        max_steps: Upper bound of the rollout length (for preallocation and accounting).
        needs_uncertainty: False when decisions never look at uncertainty, so the trainer need not compute it
            (or synchronize a GPU) per step.
    """

    max_steps: int
    needs_uncertainty: bool = False

    def should_stop(self, step_i: int, batch_uncertainty: float | None = None) -> bool:
        """Called after forecast step ``step_i`` (1-based) with its batch uncertainty (None if not needed)."""
        raise NotImplementedError

    def wants_uncertainty(self, step_i: int) -> bool:
        """Whether :meth:`should_stop` reads the uncertainty at ``step_i`` (lets the trainer skip syncs)."""
        return self.needs_uncertainty


def _check_steps(name: str, value: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ConfigError(f"{name} must be an integer >= 1, got {value!r}")


class Fixed(HorizonSchedule):
    """Always ``horizon`` forecast steps (fixed-32, fixed-8, RWM-U, warm-up phases)."""

    def __init__(self, horizon: int) -> None:
        _check_steps("Fixed horizon", horizon)
        self.max_steps = horizon

    def should_stop(self, step_i: int, batch_uncertainty: float | None = None) -> bool:
        return step_i >= self.max_steps

    def __repr__(self) -> str:
        return f"Fixed({self.max_steps})"


class Adaptive(HorizonSchedule):
    """Stops after the first step i with ``i >= h_min`` and ``u_i >= threshold``; never goes past ``h_max``.

    Args:
        threshold: Absolute epistemic threshold T (anchor@k calibration, paper Table anchor_thresholds, or the
            conformal quantile of :mod:`worldmodel.conformal`).
        h_min: Steps always taken (gradients flow through at least h_min steps); the paper uses 4.
        h_max: Maximum rollout length (32).
    """

    needs_uncertainty = True

    def __init__(self, threshold: float, h_min: int = 4, h_max: int = 32) -> None:
        _check_steps("Adaptive h_min", h_min)
        _check_steps("Adaptive h_max", h_max)
        if h_min > h_max or not math.isfinite(threshold):
            raise ConfigError(f"Adaptive: need finite threshold and h_min <= h_max, got {threshold}, {h_min}, {h_max}")
        self.threshold, self.h_min, self.max_steps = float(threshold), h_min, h_max

    def wants_uncertainty(self, step_i: int) -> bool:
        return self.h_min <= step_i < self.max_steps

    def should_stop(self, step_i: int, batch_uncertainty: float | None = None) -> bool:
        if step_i >= self.max_steps:
            return True
        if step_i < self.h_min:
            return False
        if batch_uncertainty is None:
            raise ValueError(f"Adaptive.should_stop: step {step_i} >= h_min={self.h_min} needs the uncertainty")
        return batch_uncertainty >= self.threshold

    def __repr__(self) -> str:
        return f"Adaptive(threshold={self.threshold}, h_min={self.h_min}, h_max={self.max_steps})"


class Scripted:
    """A recorded per-iteration rollout-length schedule, replayed without uncertainty (paper, Robustness).

    Args:
        lengths: Rollout length of every training iteration, indexed by absolute iteration (as the trainer logs
            them), e.g. from an adaptive anchor@2 run.
    """

    def __init__(self, lengths: Sequence[int]) -> None:
        for i, length in enumerate(lengths):
            _check_steps(f"Scripted lengths[{i}]", length)
        self.lengths = list(lengths)

    def at(self, iteration: int) -> Fixed:
        """The fixed horizon replayed at ``iteration``.

        Raises:
            ConfigError: If the recording has no entry for ``iteration``.
        """
        if not 0 <= iteration < len(self.lengths):
            raise ConfigError(
                f"Scripted schedule has {len(self.lengths)} recorded iterations, iteration {iteration} was asked; "
                "record a run at least as long as this one"
            )
        return Fixed(self.lengths[iteration])


def rollout_length(schedule: HorizonSchedule, uncertainty_at: Callable[[int], float]) -> int:
    """Reference rollout loop: the number of forecast steps a schedule takes given u_i = uncertainty_at(i)."""
    step = 1
    while True:
        u = uncertainty_at(step) if schedule.wants_uncertainty(step) else None
        if schedule.should_stop(step, u) or step >= schedule.max_steps:
            return step
        step += 1


@dataclass
class TruncationConfig:
    """Rollout truncation over training iterations: warm-up phases and the main phase's mode (``truncation:``
    of a ``train-wm`` config; paper, Warm-Up Strategy and Baseline)."""

    mode: TrainingMode = "adaptive"
    """``fixed`` (fixed-32 / fixed-8 after warm-up), ``adaptive``, ``scripted`` (replay) or ``rwmu`` (full
    horizon from iteration 0, no warm-up, no bootstrap)."""
    iterations: int = bounded(150, low=1)
    """Total training iterations, warm-up included."""
    warmup_single_iterations: int = bounded(50, low=0)
    """Bootstrap single-step warm-up iterations (horizon 1)."""
    warmup_full_iterations: int = bounded(10, low=0)
    """Full-horizon (h_max) warm-up iterations after the single-step ones; anchor@k is calibrated here."""
    h_min: int = bounded(4, low=1)
    """Adaptive: forecast steps always taken."""
    h_max: int | None = bounded(None, low=1, none=True)
    """Maximum / full rollout horizon; ``None`` = the data's forecast length (32)."""
    fixed_horizon: int = bounded(32, low=1)
    """``fixed`` mode: main-phase horizon (32 or 8)."""
    threshold: float | Literal["conformal"] | None = bounded(None, low=0, none=True, words=("conformal",))
    """``adaptive``: epistemic threshold T (paper Table anchor_thresholds, e.g. 0.1332 for Ant anchor@2); may be
    set after calibration with :meth:`TrainingSchedule.with_threshold`. ``null``: T is the anchor@k threshold of
    ``threshold_file``; ``conformal``: T is its conformal threshold at ``anchor`` and ``alpha`` (the (1 - alpha)
    split-conformal quantile of the anchor-step u of held-out rollouts, :mod:`worldmodel.conformal`)."""
    threshold_file: str | None = None
    """``adaptive`` without a number in ``threshold``: a frozen-thresholds YAML written by ``mopo calibrate``; T is
    its entry for this model's estimator at ``anchor``. The entry must have been calibrated on the task and state
    layout of ``data.path`` (:func:`worldmodel.thresholds.check_source`)."""
    anchor: int = bounded(2, low=1)
    """anchor@k of the frozen threshold looked up in ``threshold_file`` (the paper's default is anchor@2); for
    ``threshold: conformal``, the forecast step k whose u the conformal quantile is of."""
    alpha: float = bounded(0.1, 0, 1, open_low=True, open_high=True)
    """``threshold: conformal``: the miscoverage alpha; the file's conformal entry must have been calibrated at this
    alpha (``mopo calibrate ... alpha=<alpha>``)."""
    scripted_lengths: list[int] = bounded([], low=1)
    """``scripted``: recorded rollout length per absolute iteration (warm-up included)."""
    scripted_from: str | None = None
    """``scripted`` without ``scripted_lengths``: a run folder whose ``metrics.jsonl`` rollout lengths are replayed
    (each iteration's executed length, rounded), e.g. an adaptive anchor@2 run of the same seed."""
    bootstrap_in_full_warmup: bool = False
    """Whether bootstrap weights also apply in the full-horizon warm-up (paper: bootstrap *single-step* warm-up)."""

    def __post_init__(self) -> None:
        check_ranges(self, "truncation")
        warmup = self.warmup_single_iterations + self.warmup_full_iterations
        if self.mode != "rwmu" and warmup > self.iterations:
            raise ConfigError(
                f"truncation: the warm-up (warmup_single_iterations + warmup_full_iterations = {warmup}) is longer "
                f"than the run (iterations = {self.iterations}); shorten the warm-up or raise truncation.iterations"
            )
        if self.h_max is not None and self.h_min > self.h_max:
            raise ConfigError(f"truncation: h_min={self.h_min} must not exceed h_max={self.h_max}")


PHASES: tuple[Phase, ...] = ("warmup_single", "warmup_full", "main")


@dataclass(frozen=True)
class IterationPlan:
    """What one training iteration does.

    Attributes:
        phase: ``warmup_single``, ``warmup_full`` or ``main``.
        bootstrap: Whether per-head bootstrap weights apply.
        horizon: The rollout schedule of this iteration.
    """

    phase: Phase
    bootstrap: bool
    horizon: HorizonSchedule

    @property
    def phase_index(self) -> int:
        """0, 1, 2 for warmup_single, warmup_full, main (for numeric logs)."""
        return PHASES.index(self.phase)


class TrainingSchedule:
    """Phase accounting of the paper: 50 bootstrap single-step, 10 full-horizon warm-up iterations, then main.

    Example (cumulative rollout steps over 150 iterations): fixed-32 50 + 100*32 = 3,250; fixed-8
    50 + 10*32 + 90*8 = 1,090; RWM-U 150*32 = 4,800.

    Args:
        config: The truncation settings (``TrainConfig.truncation``).
        forecast: Forecast rows in a training window; the default ``h_max`` and an upper bound of every horizon.
        kind: Uncertainty estimator (``ModelConfig.kind``), recorded as :attr:`estimator_key` with calibrations.

    Raises:
        ConfigError: If a horizon does not fit the windows or the scripted recording is empty.
    """

    def __init__(self, config: TruncationConfig, forecast: int | None = None, kind: str = "ensemble") -> None:
        self.config = config
        self.estimator_key = kind
        self.h_max = config.h_max if config.h_max is not None else (forecast if forecast is not None else 32)
        if config.h_min > self.h_max:
            raise ConfigError(f"truncation.h_min={config.h_min} exceeds the maximum horizon {self.h_max}")
        horizons = {"fixed": [config.fixed_horizon], "scripted": config.scripted_lengths}.get(config.mode, [])
        longest = max([self.h_max, *horizons])
        if forecast is not None and longest > forecast:
            raise ConfigError(
                f"truncation asks for {longest} forecast steps but windows hold {forecast}; lower the horizon or "
                "raise data.forecast"
            )
        if config.mode == "scripted" and not config.scripted_lengths:
            raise ConfigError("truncation.scripted_lengths is empty; pass the rollout lengths of a recorded run")
        self._forecast = forecast
        self._scripted = Scripted(config.scripted_lengths) if config.mode == "scripted" else None

    @property
    def total_iterations(self) -> int:
        return self.config.iterations

    def with_threshold(self, threshold: float) -> TrainingSchedule:
        """A copy with the adaptive threshold set (after anchor@k calibration)."""
        config = dataclasses.replace(self.config, threshold=float(threshold))
        return TrainingSchedule(config, self._forecast, self.estimator_key)

    def phase_for_iteration(self, iteration: int) -> Phase:
        """Phase name of a 0-based iteration."""
        c = self.config
        if c.mode == "rwmu" or iteration >= c.warmup_single_iterations + c.warmup_full_iterations:
            return "main"
        return "warmup_single" if iteration < c.warmup_single_iterations else "warmup_full"

    def plan(self, iteration: int) -> IterationPlan:
        """Phase, bootstrap flag and rollout schedule of a 0-based iteration.

        Raises:
            ConfigError: For an adaptive main phase without a threshold, or past a scripted recording.
        """
        c = self.config
        phase = self.phase_for_iteration(iteration)
        if phase == "warmup_single":
            return IterationPlan(phase, True, Fixed(1))
        if phase == "warmup_full":
            return IterationPlan(phase, c.bootstrap_in_full_warmup, Fixed(self.h_max))
        if c.mode == "rwmu":
            horizon: HorizonSchedule = Fixed(self.h_max)
        elif c.mode == "fixed":
            horizon = Fixed(c.fixed_horizon)
        elif self._scripted is not None:
            horizon = self._scripted.at(iteration)
        else:
            if c.threshold is None or isinstance(c.threshold, str):
                raise ConfigError(
                    f"adaptive mode reached the main phase at iteration {iteration} without a threshold "
                    f"(truncation.threshold={c.threshold!r} was not resolved); set truncation.threshold (e.g. 0.1332 "
                    "for Ant anchor@2) or truncation.threshold_file"
                )
            horizon = Adaptive(c.threshold, c.h_min, self.h_max)
        return IterationPlan(phase, False, horizon)

    def planned_rollout_steps(self, iterations: int | None = None) -> int:
        """Cumulative rollout steps of the first ``iterations`` (default all) iterations when every iteration
        runs to ``max_steps``: exact for fixed, scripted and RWM-U, an upper bound for adaptive."""
        count = self.total_iterations if iterations is None else iterations
        return sum(self.plan(i).horizon.max_steps for i in range(count))
