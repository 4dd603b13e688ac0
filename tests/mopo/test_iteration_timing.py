"""The split of PPO iterations from timed intervals: hand-computed parts, the remainders, the iteration bounds; the
profiler's refusals (``tests/test_ppo_iteration.py`` runs it on real MOPO-PPO and simulator loops)."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from mopo.policy.iteration_timing import Interval, IterationProfiler, mean_split, split_iterations

ENV = {"max_episode_length": 10, "device": "cpu", "cfg": {}}
"""The attributes a wrapped env must have besides its sizes (``VecEnvWrapper`` copies them)."""


def one_iteration(start: float) -> list[Interval]:
    """Two steps (act 1 s, env 2 s, storage 0.5 s, 0.25 s untimed after each) and a 3 s update, from ``start``."""
    intervals = []
    at = start
    for _ in range(2):
        intervals += [
            Interval("policy_inference", at, at + 1),
            Interval("env_step", at + 1, at + 3),
            Interval("rollout_storage", at + 3, at + 3.5),
        ]
        at += 3.75
    return [*intervals, Interval("update", at, at + 3)]


def test_parts_are_hand_computed_and_the_last_iteration_has_no_end() -> None:
    intervals = one_iteration(0) + one_iteration(12) + one_iteration(24)  # 1.5 s of logging after each update
    splits = split_iterations(reversed(intervals))  # any order
    assert len(splits) == 2  # the third has no successor
    for split in splits:
        assert split.seconds == {
            "env_step": 4,
            "policy_inference": 2,
            "rollout_storage": 1,
            "other_collection": 0.5,
            "update": 3,
            "logging_other": 1.5,
        }
        assert split.iteration_s == 12  # first act to the next first act
        assert sum(split.shares().values()) == pytest.approx(100)
    assert mean_split(splits).seconds == splits[0].seconds


def test_the_profiler_refuses_a_runner_without_the_timed_algorithm() -> None:
    profiler = IterationProfiler()
    with pytest.raises(ValueError, match="wrap the env and attach"):
        profiler.splits()
    runner = SimpleNamespace(alg=object(), env=profiler.wrap_env(SimpleNamespace(num_envs=1, num_actions=1, **ENV)))
    with pytest.raises(ValueError, match=r"algorithm=IterationProfiler\.algorithm"):
        profiler.attach(runner)  # type: ignore[arg-type]  # only the two attributes attach reads
