"""The kind of a dataset: which rows its statistics read, and the match rule, against hand-computed numbers."""

from __future__ import annotations

import numpy as np

from worldmodel.data.kind import STATISTICS_TOLERANCE, check_kind, kind_differences, sample_rows

NAMES = ["height[0]", "speed[0]"]


def kind(**changes: object) -> dict[str, object]:
    fields = {
        "collection": {"task": "ant", "ppo": {"learning_rate": 1e-3, "gamma": 0.99}},
        "transitions": 1000,
        "state_mean": [0.5, 0.0],
        "state_std": [0.1, 2.0],
    }
    return {**fields, **changes}


def test_sample_rows_reads_all_of_a_small_dataset_and_spread_blocks_of_a_large_one() -> None:
    np.testing.assert_array_equal(sample_rows(100), np.arange(100))
    rows = sample_rows(10_000_000)
    assert rows.size == 1024 * 64 and rows[0] == 0 and rows[-1] == 10_000_000 - 1
    assert (np.diff(rows) > 0).all()  # in order, no row twice: blocks do not overlap


def test_the_same_kind_has_no_differences() -> None:
    assert kind_differences(kind(), kind(), NAMES) == []
    assert kind_differences(kind(), kind(transitions=1020), NAMES) == []  # 2 %: within the size tolerance
    assert kind_differences(kind(state_mean=None, state_std=None), kind(state_mean=[9.0, 9.0]), NAMES) == []


def test_each_difference_is_named() -> None:
    (collection,) = kind_differences(kind(), kind(collection={"task": "ant", "ppo": {"gamma": 0.9}}), NAMES)
    assert collection == "collection config ppo.learning_rate 0.001 vs absent; ppo.gamma 0.99 vs 0.9"
    assert kind_differences(kind(), kind(transitions=1021), NAMES) == ["transitions 1000 vs 1021"]
    # height's mean moves by 0.1 = 1 std of 0.1; speed agrees: root mean square sqrt((1 + 0) / 2) = 0.71.
    (statistics,) = kind_differences(kind(), kind(state_mean=[0.6, 0.0]), NAMES)
    assert statistics.startswith("state mean and std differ by 0.71 std") and "most in height[0] 1" in statistics
    # speed's std moves by 0.5 of 2.0: 0.25 / sqrt(2) = 0.18, within the tolerance.
    assert 0.25 / np.sqrt(2) < STATISTICS_TOLERANCE
    assert kind_differences(kind(), kind(state_std=[0.1, 1.5]), NAMES) == []


def test_malformed_kinds_are_named() -> None:
    assert check_kind(kind(), 2) == ""
    assert "should hold collection" in check_kind({"transitions": 3}, 2)
    assert check_kind(kind(transitions=-1), 2) == "kind.transitions should be a non-negative integer"
    assert check_kind(kind(state_mean=[1.0]), 2) == "kind.state_mean should be null or a list of 2 numbers"
