"""Statistics over seeds behind every verdict of the reports (:mod:`mopo.reports.compare_summary`,
:mod:`mopo.reports.sweep_summary`): paired differences with a t-interval, the verdict an interval allows, and a
permutation test of a trend.

A comparison "A against B" pairs the seeds both sides have: runs with the same seed share the data order and the
initialization stream, so the per-seed difference cancels what the seeds share and leaves what A and B change.

- :func:`paired_difference` / :func:`paired_relative`: the mean over the common seeds of ``a - b`` / ``a / b - 1``
  with a two-sided :data:`CONFIDENCE` Student-t interval (:func:`t_interval`), and the number of seeds in it.
- :func:`judge`: "better", "worse" or "no measurable difference" from the interval alone (0 inside it: no measurable
  difference); "one seed: no comparison" when one seed has both (no spread to build an interval from).
- :func:`permutation_trend`: Spearman's ρ of ``y`` over ``x`` and its two-sided permutation p-value; a trend needs
  |ρ| >= :data:`TREND_MIN_RHO` and p < :data:`TREND_LEVEL`.

Why a t-interval and no bootstrap: the reports have 1 to 3 seeds. A bootstrap over 3 values has 10 distinct resamples
and its percentile interval lies inside the values' range, far too narrow; the t-interval widens as it should with
few seeds (t = 12.7 for 2 seeds, 4.30 for 3). It assumes roughly normal per-seed differences, which 3 seeds cannot
check; the permutation test of a trend assumes nothing of the kind.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from typing import Literal, TypedDict

import numpy as np

CONFIDENCE = 0.95
"""Two-sided level of every interval in the reports."""

TREND_MIN_RHO = 0.5
"""Smallest |Spearman ρ| called a trend: Cohen's conventional "large" correlation, so that many cells cannot make a
weak association significant. Set from that convention, not from the sweeps it judges."""

TREND_LEVEL = 0.05
"""A trend's permutation p-value must be below this."""

EXACT_LIMIT = 10_000
"""Up to this many arrangements the permutation test enumerates them all (exact p); beyond, it draws
:data:`PERMUTATIONS` of them with a fixed seed."""

PERMUTATIONS = 9_999
"""Random arrangements of a permutation test too large to enumerate."""


class Interval(TypedDict):
    """A mean over seeds with its :data:`CONFIDENCE` t-interval (a plain dict, so the reports' JSON holds it as is).

    Attributes:
        mean: Mean of the per-seed values (NaN without any).
        low: Lower end of the interval (NaN with fewer than 2 seeds).
        high: Upper end of the interval (NaN with fewer than 2 seeds).
        seeds: Seeds in the mean.
    """

    mean: float
    low: float
    high: float
    seeds: int


Verdict = Literal["better", "worse", "no measurable difference", "one seed: no comparison", "no common seed"]


def _two_sided_probability(t: float, df: int) -> float:
    """P(|T| <= t) for Student's t with integer ``df`` degrees of freedom (Abramowitz & Stegun 26.7.3 and 26.7.4)."""
    theta = math.atan(t / math.sqrt(df))
    cos2 = math.cos(theta) ** 2
    if df % 2 == 0:
        term = total = 1.0
        for k in range(1, df // 2):
            term *= (2 * k - 1) / (2 * k) * cos2
            total += term
        return math.sin(theta) * total
    term, total = 1.0, 1.0 if df > 1 else 0.0
    for k in range(1, (df - 1) // 2):
        term *= 2 * k / (2 * k + 1) * cos2
        total += term
    return 2.0 / math.pi * (theta + math.sin(theta) * math.cos(theta) * total)


def t_quantile(confidence: float, df: int) -> float:
    """The t such that P(|T| <= t) = ``confidence`` for ``df`` degrees of freedom (bisection, to 1e-10)."""
    high = 1.0
    while _two_sided_probability(high, df) < confidence:
        high *= 2.0
    low = 0.0
    while high - low > 1e-10:
        middle = 0.5 * (low + high)
        low, high = (middle, high) if _two_sided_probability(middle, df) < confidence else (low, middle)
    return 0.5 * (low + high)


def t_interval(values: Sequence[float | None]) -> Interval:
    """Mean of the finite ``values`` with its two-sided :data:`CONFIDENCE` t-interval (sample std, n - 1 dof)."""
    array = np.array([np.nan if v is None else v for v in values], dtype=float)
    finite = array[np.isfinite(array)]
    nan = float("nan")
    if len(finite) == 0:
        return Interval(mean=nan, low=nan, high=nan, seeds=0)
    mean = float(finite.mean())
    if len(finite) == 1:
        return Interval(mean=mean, low=nan, high=nan, seeds=1)
    half = t_quantile(CONFIDENCE, len(finite) - 1) * float(finite.std(ddof=1)) / math.sqrt(len(finite))
    return Interval(mean=mean, low=mean - half, high=mean + half, seeds=len(finite))


def common_seeds(a: Mapping[int, float | None], b: Mapping[int, float | None]) -> list[int]:
    """The seeds (sorted) where both ``a`` and ``b`` hold a finite value."""

    def finite(values: Mapping[int, float | None], seed: int) -> bool:
        return values.get(seed) is not None and math.isfinite(values[seed])

    return sorted(seed for seed in a if finite(a, seed) and finite(b, seed))


def paired_difference(a: Mapping[int, float | None], b: Mapping[int, float | None]) -> Interval:
    """Mean of ``a[s] - b[s]`` over :func:`common_seeds` with its t-interval; ``a``, ``b`` map seed -> value."""
    return t_interval([a[seed] - b[seed] for seed in common_seeds(a, b)])


def paired_relative(a: Mapping[int, float | None], b: Mapping[int, float | None]) -> Interval:
    """Mean of ``a[s] / b[s] - 1`` over :func:`common_seeds` with its t-interval (-0.6: 60 % less than ``b``); each
    seed's ratio first, so a seed with a large ``b`` weighs no more than the others. A seed where ``b`` is 0 has no
    ratio and is not counted."""
    return t_interval([a[seed] / b[seed] - 1.0 if b[seed] != 0 else None for seed in common_seeds(a, b)])


def judge(interval: Interval, better: Literal["lower", "higher"]) -> Verdict:
    """The verdict on a difference ``a - b`` (or ``a / b - 1``) that its interval allows: "better" or "worse" when the
    interval lies on one side of 0 (``better`` says which side is good), else "no measurable difference"."""
    if interval["seeds"] == 0:
        return "no common seed"
    if interval["seeds"] == 1:
        return "one seed: no comparison"
    if interval["low"] <= 0.0 <= interval["high"]:
        return "no measurable difference"
    lower = interval["high"] < 0.0
    return "better" if lower == (better == "lower") else "worse"


def describe(interval: Interval, fmt: str = "{:.3g}", scale: float = 1.0, unit: str = "") -> str:
    """``"-60% [-66%, -54%]"`` (with ``fmt="{:+.0f}", scale=100, unit="%"``); the bare value with one seed (no
    interval); ``"n/a"`` without a seed. The caller states the number of seeds (once per sentence or table row)."""
    if interval["seeds"] == 0:
        return "n/a"
    value = f"{fmt.format(interval['mean'] * scale)}{unit}"
    if interval["seeds"] == 1:
        return value
    return f"{value} [{fmt.format(interval['low'] * scale)}{unit}, {fmt.format(interval['high'] * scale)}{unit}]"


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman's rank correlation of (n,) ``x`` and ``y`` (average ranks on ties); NaN when a side is constant."""
    rx, ry = _ranks(np.asarray(x, dtype=float)), _ranks(np.asarray(y, dtype=float))
    if rx.std() == 0 or ry.std() == 0:
        return float("nan")
    return float(np.corrcoef(rx, ry)[0, 1])


def _ranks(values: np.ndarray) -> np.ndarray:
    order = np.empty(len(values))
    order[values.argsort(kind="stable")] = np.arange(len(values))
    for value in np.unique(values):
        order[values == value] = order[values == value].mean()
    return order


class Trend(TypedDict):
    """:func:`permutation_trend`'s answer.

    Attributes:
        rho: Spearman's ρ of the points (NaN when x or y is constant).
        p_value: Two-sided permutation p-value of ρ (NaN with ρ).
        arrangements: Arrangements of x the p-value was computed over.
        exact: Whether those were every arrangement (else :data:`PERMUTATIONS` seeded draws).
        verdict: "increasing" or "decreasing" when |ρ| >= :data:`TREND_MIN_RHO` and p < :data:`TREND_LEVEL`, else
            "no trend".
    """

    rho: float
    p_value: float
    arrangements: int
    exact: bool
    verdict: Literal["increasing", "decreasing", "no trend"]


def permutation_trend(
    x: Sequence[float], y: Sequence[float], strata: Sequence[int] | None = None, seed: int = 0
) -> Trend:
    """Whether ``y`` rises or falls with ``x`` (both (n,)): Spearman's ρ and its two-sided permutation p-value.

    With no trend, which point got which x is exchangeable within a stratum (a seed: its cells share the seed's
    randomness), so x is permuted within each of ``strata`` (None: one stratum). Every arrangement is enumerated when
    there are at most :data:`EXACT_LIMIT` (p = the share with |ρ*| >= |ρ|, the observed one included); otherwise
    :data:`PERMUTATIONS` arrangements are drawn with ``seed`` and p = (1 + #{|ρ*| >= |ρ|}) / (1 + draws) (Phipson
    and Smyth 2010, never 0).
    """
    xs, ys = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    labels = np.zeros(len(xs), dtype=int) if strata is None else np.asarray(strata)
    if not (xs.shape == ys.shape == labels.shape and xs.ndim == 1):
        raise ValueError(f"permutation_trend: x, y and strata must be (n,), got {xs.shape}, {ys.shape}, {labels.shape}")
    rho = spearman(xs, ys)
    if not math.isfinite(rho):
        return Trend(rho=float("nan"), p_value=float("nan"), arrangements=0, exact=True, verdict="no trend")
    groups = [np.flatnonzero(labels == label) for label in np.unique(labels)]
    count = math.prod(math.factorial(len(group)) for group in groups)
    exact = count <= EXACT_LIMIT
    indices = _all_arrangements(groups, len(xs)) if exact else _drawn_arrangements(groups, len(xs), seed)
    rx, ry = _ranks(xs), _ranks(ys)
    rx, ry = rx - rx.mean(), ry - ry.mean()
    null = rx[indices] @ ry / (np.linalg.norm(rx) * np.linalg.norm(ry))
    extreme = int(np.sum(np.abs(null) >= abs(rho) - 1e-12))  # the tolerance keeps ties with the observed ρ
    p_value = extreme / len(indices) if exact else (1 + extreme) / (1 + len(indices))
    trend = abs(rho) >= TREND_MIN_RHO and p_value < TREND_LEVEL
    verdict = ("increasing" if rho > 0 else "decreasing") if trend else "no trend"
    return Trend(rho=rho, p_value=p_value, arrangements=len(indices), exact=exact, verdict=verdict)


def _all_arrangements(groups: list[np.ndarray], n: int) -> np.ndarray:
    """Every permutation of the indices within each group, as index arrays. Shape: (prod of |group|!, n)."""
    rows = []
    for choice in itertools.product(*(itertools.permutations(group) for group in groups)):
        index = np.arange(n)
        for group, permuted in zip(groups, choice, strict=True):
            index[group] = permuted
        rows.append(index)
    return np.array(rows)


def _drawn_arrangements(groups: list[np.ndarray], n: int, seed: int) -> np.ndarray:
    """:data:`PERMUTATIONS` random within-group permutations drawn with ``seed``. Shape: (PERMUTATIONS, n)."""
    rng = np.random.default_rng(seed)
    index = np.tile(np.arange(n), (PERMUTATIONS, 1))
    for group in groups:
        index[:, group] = rng.permuted(np.tile(group, (PERMUTATIONS, 1)), axis=1)
    return index
