"""The reports' statistics on hand-made numbers: t quantiles against the table, paired seeds, the interval verdict,
Spearman and the permutation trend on a monotone and a flat sweep."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mopo.evaluation.paired_stats import (
    PERMUTATIONS,
    common_seeds,
    describe,
    judge,
    paired_difference,
    paired_relative,
    permutation_trend,
    spearman,
    t_interval,
    t_quantile,
)


@pytest.mark.parametrize(("df", "table"), [(1, 12.706), (2, 4.303), (3, 3.182), (4, 2.776), (10, 2.228), (30, 2.042)])
def test_t_quantile_matches_the_table(df: int, table: float) -> None:
    assert t_quantile(0.95, df) == pytest.approx(table, abs=1e-3)


def test_t_interval_by_hand() -> None:
    interval = t_interval([1.0, 2.0, 3.0, None, float("nan")])  # std 1 over 3 seeds: half width 4.303 / sqrt(3)
    assert interval["seeds"] == 3 and interval["mean"] == 2.0
    assert interval["high"] - 2.0 == pytest.approx(4.3027 / math.sqrt(3), abs=1e-4)
    one = t_interval([5.0])
    assert one["seeds"] == 1 and one["mean"] == 5.0 and math.isnan(one["low"]) and math.isnan(one["high"])
    assert t_interval([])["seeds"] == 0


def test_only_the_seeds_both_have_are_paired() -> None:
    variant = {0: 900.0, 1: float("nan"), 2: 900.0, 3: 10.0}  # seed 1 never reached; seed 3 has no reference
    reference = {0: 1000.0, 1: 1600.0, 2: 1000.0}
    assert common_seeds(variant, reference) == [0, 2]
    relative = paired_relative(variant, reference)
    assert relative["seeds"] == 2 and relative["mean"] == pytest.approx(-0.1)  # unpaired means: 900 / 1200 - 1 = -25%
    assert paired_difference(variant, reference)["mean"] == pytest.approx(-100.0)
    assert paired_relative({0: 1.0}, {0: 0.0})["seeds"] == 0  # no ratio to a reference of 0


def test_the_verdict_comes_from_the_interval_alone() -> None:
    straddles = paired_difference({0: 1.0, 1: -1.0, 2: 0.5}, {0: 0.0, 1: 0.0, 2: 0.0})
    assert straddles["low"] < 0 < straddles["high"]
    assert judge(straddles, "lower") == judge(straddles, "higher") == "no measurable difference"
    lower = paired_difference({0: 0.30, 1: 0.31, 2: 0.29}, {0: 0.40, 1: 0.42, 2: 0.41})
    assert lower["high"] < 0
    assert judge(lower, "lower") == "better" and judge(lower, "higher") == "worse"
    higher = paired_difference({0: 0.40, 1: 0.42, 2: 0.41}, {0: 0.30, 1: 0.31, 2: 0.29})
    assert judge(higher, "lower") == "worse" and judge(higher, "higher") == "better"
    # One seed: 0.397 against 0.396 is no comparison, however the two numbers fall.
    assert judge(paired_difference({0: 0.397}, {0: 0.396}), "lower") == "one seed: no comparison"
    assert judge(paired_difference({0: 1.0}, {1: 1.0}), "lower") == "no common seed"
    # An exact count (the same ratio in every seed) has a zero-width interval and a verdict.
    assert judge(paired_relative({0: 545.0, 1: 545.0}, {0: 1625.0, 1: 1625.0}), "lower") == "better"


def test_describe() -> None:
    relative = paired_relative({0: 40.0, 1: 40.0}, {0: 100.0, 1: 100.0})
    assert describe(relative, "{:+.0f}", 100.0, "%") == "-60% [-60%, -60%]"
    assert describe(t_interval([0.5]), "{:.2f}") == "0.50"
    assert describe(t_interval([])) == "n/a"


def test_spearman() -> None:
    assert spearman(np.array([0.0, 1.0, 2.0]), np.array([9.0, 4.0, 1.0])) == pytest.approx(-1.0)
    assert spearman(np.array([0.0, 1.0, 2.0, 3.0]), np.array([1.0, 3.0, 2.0, 4.0])) == pytest.approx(0.8)
    assert np.isnan(spearman(np.array([0.0, 1.0]), np.array([2.0, 2.0])))


LAMBDAS = np.array([0.0, 0.5, 1.0, 2.0, 5.0])


def test_permutation_trend_on_a_monotone_sweep() -> None:
    # One seed, 5 λ: exact over the 5! = 120 orders; a perfect ρ = -1 has p = 2/120 (it and its mirror).
    exact = permutation_trend(LAMBDAS, 10.0 - LAMBDAS)
    assert exact["exact"] and exact["arrangements"] == 120
    assert exact["rho"] == pytest.approx(-1.0) and exact["p_value"] == pytest.approx(2 / 120)
    assert exact["verdict"] == "decreasing"
    # ρ = -0.9 over 5 means is not enough at the 5% level (p = 10/120): one swap from monotone.
    swapped = permutation_trend(LAMBDAS, np.array([4.0, 5.0, 3.0, 2.0, 1.0]))
    assert swapped["rho"] == pytest.approx(-0.9) and swapped["p_value"] == pytest.approx(10 / 120)
    assert swapped["verdict"] == "no trend"
    # 3 seeds x 5 λ, λ permuted within each seed: (5!)^3 arrangements, so seeded draws; noise smaller than the trend.
    x, seeds = np.repeat(LAMBDAS, 3), np.tile([0, 1, 2], 5)
    y = 1.0 + 0.2 * x + np.tile([0.05, -0.1, 0.1], 5)
    drawn = permutation_trend(x, y, seeds)
    assert not drawn["exact"] and drawn["arrangements"] == PERMUTATIONS
    assert drawn["rho"] > 0.9 and drawn["p_value"] < 0.01 and drawn["verdict"] == "increasing"
    assert permutation_trend(x, y, seeds) == drawn  # seeded: the same p on a rerun
    assert permutation_trend(x, y, seeds, seed=1)["verdict"] == "increasing"


def test_permutation_trend_on_a_flat_sweep() -> None:
    # Seed noise larger than any effect of λ, with no order in it.
    x, seeds = np.repeat(LAMBDAS, 3), np.tile([0, 1, 2], 5)
    y = np.array([3.0, 1.0, 2.0, 1.5, 2.5, 1.0, 2.9, 1.1, 2.0, 1.2, 3.1, 1.9, 2.0, 1.0, 2.6])
    flat = permutation_trend(x, y, seeds)
    assert abs(flat["rho"]) < 0.5 and flat["p_value"] > 0.05 and flat["verdict"] == "no trend"
    # Two λ values with 3 seeds: 2^3 = 8 arrangements, the smallest p is 2/8, never a trend.
    two = permutation_trend(np.repeat([0.0, 1.0], 3), np.array([9.0, 8.0, 7.0, 4.0, 3.0, 2.0]), np.tile([0, 1, 2], 2))
    assert two["exact"] and two["arrangements"] == 8 and two["p_value"] == pytest.approx(2 / 8)
    assert two["verdict"] == "no trend"
    constant = permutation_trend(LAMBDAS, np.ones(5))
    assert math.isnan(constant["rho"]) and constant["verdict"] == "no trend"
