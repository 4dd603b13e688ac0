from __future__ import annotations

import pytest

from worldmodel.base.errors import ConfigError
from worldmodel.truncation.schedules import (
    Adaptive,
    Fixed,
    Scripted,
    TrainingSchedule,
    TruncationConfig,
    rollout_length,
)


def _sequence(values: list[float]):
    def at(step: int) -> float:
        return values[step - 1]

    return at


def test_fixed_runs_exactly_its_horizon() -> None:
    assert rollout_length(Fixed(8), _sequence([])) == 8
    assert not Fixed(8).needs_uncertainty and not Fixed(8).wants_uncertainty(3)
    with pytest.raises(ConfigError, match="Fixed horizon"):
        Fixed(0)


def test_adaptive_stops_at_first_step_reaching_threshold_from_h_min() -> None:
    schedule = Adaptive(threshold=0.5, h_min=4, h_max=32)
    # exceeded at steps 2 and 3 (ignored, below h_min), below at 4-6, reached exactly at step 7
    values = [0.1, 0.9, 0.9, 0.2, 0.3, 0.4, 0.5, 0.9] + [0.9] * 24
    assert rollout_length(schedule, _sequence(values)) == 7
    assert rollout_length(schedule, _sequence([0.9] * 32)) == 4  # never below h_min
    assert rollout_length(schedule, _sequence([0.0] * 32)) == 32  # never past h_max
    assert rollout_length(Adaptive(0.5, h_min=1, h_max=3), _sequence([0.7, 0.0, 0.0])) == 1


def test_adaptive_asks_for_uncertainty_only_from_h_min() -> None:
    schedule = Adaptive(threshold=0.5, h_min=4, h_max=32)
    asked: list[int] = []

    def at(step: int) -> float:
        asked.append(step)
        return 0.0

    rollout_length(schedule, at)
    assert asked == list(range(4, 32))
    assert schedule.should_stop(2, None) is False
    with pytest.raises(ValueError, match="needs the uncertainty"):
        schedule.should_stop(5, None)
    assert schedule.should_stop(32, 0.0)


def test_adaptive_rejects_bad_arguments() -> None:
    with pytest.raises(ConfigError, match="h_min <= h_max"):
        Adaptive(0.1, h_min=8, h_max=4)


@pytest.mark.parametrize(
    ("overrides", "expected"),
    [
        ({"mode": "fixed", "fixed_horizon": 32}, 50 + 100 * 32),
        ({"mode": "fixed", "fixed_horizon": 8}, 50 + 10 * 32 + 90 * 8),
        ({"mode": "rwmu"}, 150 * 32),
    ],
)
def test_cumulative_rollout_steps_match_paper_accounting(overrides: dict, expected: int) -> None:
    schedule = TrainingSchedule(TruncationConfig(**overrides))
    assert schedule.total_iterations == 150 and schedule.planned_rollout_steps() == expected
    total = sum(rollout_length(schedule.plan(i).horizon, _sequence([0.0] * 32)) for i in range(150))
    assert total == expected


def test_phases_and_bootstrap() -> None:
    schedule = TrainingSchedule(TruncationConfig(mode="adaptive", threshold=0.1332))
    plans = [schedule.plan(i) for i in (0, 49, 50, 59, 60, 149)]
    assert [p.phase for p in plans] == ["warmup_single"] * 2 + ["warmup_full"] * 2 + ["main"] * 2
    assert [p.bootstrap for p in plans] == [True, True, False, False, False, False]
    assert [p.horizon.max_steps for p in plans] == [1, 1, 32, 32, 32, 32]
    assert [p.phase_index for p in plans] == [0, 0, 1, 1, 2, 2]
    assert isinstance(plans[-1].horizon, Adaptive) and plans[-1].horizon.threshold == 0.1332
    rwmu = TrainingSchedule(TruncationConfig(mode="rwmu"))
    assert rwmu.phase_for_iteration(0) == "main" and not rwmu.plan(0).bootstrap


def test_adaptive_main_phase_needs_threshold() -> None:
    schedule = TrainingSchedule(TruncationConfig(mode="adaptive"))
    assert schedule.plan(59).phase == "warmup_full"
    with pytest.raises(ConfigError, match="without a threshold"):
        schedule.plan(60)
    assert schedule.with_threshold(0.08).plan(60).horizon.threshold == 0.08


def test_scripted_replays_recorded_lengths() -> None:
    recorded = [1] * 50 + [32] * 10 + [4, 5, 9, 32]
    schedule = TrainingSchedule(TruncationConfig(mode="scripted", scripted_lengths=recorded))
    lengths = [rollout_length(schedule.plan(i).horizon, _sequence([1.0] * 32)) for i in range(64)]
    assert lengths == recorded
    assert not schedule.plan(61).horizon.needs_uncertainty
    with pytest.raises(ConfigError, match="recorded iterations"):
        schedule.plan(64)
    with pytest.raises(ConfigError, match="Scripted lengths"):
        Scripted([4, 0])


def test_horizons_must_fit_the_windows() -> None:
    assert TrainingSchedule(TruncationConfig(mode="rwmu"), forecast=16).plan(0).horizon.max_steps == 16
    with pytest.raises(ConfigError, match="windows hold 16"):
        TrainingSchedule(TruncationConfig(mode="fixed", fixed_horizon=32), forecast=16)
