"""The offline λ rule of a sweep (:mod:`mopo.sweep_summary`): which λ to recommend without the simulator, and
whether the criterion behind it predicts the simulated return at all.

**The criterion** is each cell's ``confident_return``: the unpenalized imagined return of the exported
(offline-selected) checkpoint over the training-split selection starts where the model is confident, mean u along
the rollout at most u_ref (:func:`mopo.selection.confident_return`). Not the penalized imagined return: that one
subtracts λ·u/u_ref, so it falls with λ by construction and a rule that ranks λ by it picks λ = 0 on every sweep.
The confident return leaves λ out, and counts only the rollouts that stay where the model is as certain as on its
training data, so a λ whose policy earns its imagined return by exploiting the model's errors does not win by it.

**The rule** (:func:`pick_offline`): the largest λ whose criterion is not measurably below the best mean's (the
95 % t-interval of its paired difference to the best, over the seeds both have, includes 0; one seed: the best
alone). A larger penalty is the safer policy, taken as long as it costs nothing measurable on the criterion.

**Does it predict?** (:func:`criterion_prediction`): Spearman's ρ of the criterion against the simulated return
over the sweep's cells (every λ, κ and seed with both), with the permutation p-value of
:func:`mopo.paired_stats.permutation_trend` (the criterion permuted within each seed). The bar is the reports'
trend bar: it predicts when ρ >= :data:`~mopo.paired_stats.TREND_MIN_RHO` and p < :data:`~mopo.paired_stats.TREND_LEVEL`
(a positive, large, significant rank correlation). Where it does not, the report says "does not predict" and
recommends no λ. The simulator's pick (:func:`pick_simulated`, the best mean simulated return) is shown beside it
and never used by the rule.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mopo.paired_stats import (
    TREND_LEVEL,
    TREND_MIN_RHO,
    Interval,
    describe,
    judge,
    paired_difference,
    permutation_trend,
)

CRITERION = "confident_return"
"""The summary key the offline λ rule ranks by (module docstring)."""


def label(row: dict[str, Any]) -> str:
    """``"λ=1"`` or ``"λ=1, κ=2"`` of a summary row."""
    kappa = row["truncate_kappa"]
    return f"λ={row['penalty_lambda']:g}" + (f", κ={kappa:g}" if kappa is not None else "")


def seeds_phrase(interval: Interval, kind: str = "") -> str:
    """``"3 seeds"``, ``"1 paired seed"``: the count behind an interval."""
    return f"{interval['seeds']} {kind}seed{'s' if interval['seeds'] != 1 else ''}"


def pick_offline(summary: list[dict[str, Any]], key: str = CRITERION) -> dict[str, Any] | None:
    """The offline rule's row (module docstring), or None when no row has the criterion. Among equal best means the
    largest λ is the best."""
    known = [row for row in summary if np.isfinite(row[key][0])]
    if not known:
        return None
    best = max(known, key=lambda row: (row[key][0], row["penalty_lambda"]))
    close = [
        row
        for row in known
        if row is best
        or judge(paired_difference(row["per_seed"][key], best["per_seed"][key]), "higher")
        in ("no measurable difference", "better")
    ]
    return max(close, key=lambda row: (row["penalty_lambda"], row[key][0]))


def pick_simulated(summary: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The row with the best mean simulated return (what a simulator would choose), or None."""
    known = [row for row in summary if np.isfinite(row["simulated_return"][0])]
    return max(known, key=lambda row: row["simulated_return"][0]) if known else None


def criterion_prediction(summary: list[dict[str, Any]], key: str = CRITERION) -> dict[str, Any]:
    """Whether the criterion ranks the cells as the simulator does (module docstring).

    Returns:
        ``rho``, ``p_value``, ``arrangements``, ``exact`` (:func:`~mopo.paired_stats.permutation_trend`), ``cells``
        (the cells with both values) and ``predicts`` (the bar of the module docstring).
    """
    pairs = [
        (seed, criterion, row["per_seed"]["simulated_return"].get(seed))
        for row in summary
        for seed, criterion in row["per_seed"][key].items()
    ]
    finite = [(s, c, v) for s, c, v in pairs if c is not None and v is not None and np.isfinite(c) and np.isfinite(v)]
    seeds, criteria, simulated = zip(*finite, strict=True) if finite else ((), (), ())
    trend = permutation_trend(criteria, simulated, seeds)
    predicts = trend["rho"] >= TREND_MIN_RHO and trend["p_value"] < TREND_LEVEL
    return {**trend, "cells": len(finite), "predicts": bool(predicts)}


def pick_sentence(summary: list[dict[str, Any]]) -> str:
    """The verdict's λ sentence: the offline pick where the criterion predicts, else "does not predict"; the
    simulator's pick beside it."""
    offline, simulated = pick_offline(summary), pick_simulated(summary)
    if offline is None:
        return "No cell has the offline λ criterion (the confident return), so the offline rule picks no λ."
    prediction = criterion_prediction(summary)
    how = (
        f"Spearman ρ = {prediction['rho']:+.2f} with the simulated return over {prediction['cells']} cells, "
        f"permutation p = {prediction['p_value']:.2g} (criterion permuted within each seed); the criterion predicts "
        f"when ρ ≥ {TREND_MIN_RHO:g} and p < {TREND_LEVEL:g}"
    )
    if not prediction["predicts"]:
        text = (
            "The offline λ criterion (unpenalized imagined return over the training starts where mean u ≤ u_ref) "
            f"does not predict the simulated return on this sweep ({how}), so no λ is recommended offline."
        )
        if simulated is not None:
            best = simulated["simulated_return"][0]
            text += f" The simulator's best is {label(simulated)} (simulated return {best:.3g})."
        return text
    text = (
        f"On this data pick {label(offline)} (offline rule: the largest λ whose confident return is not measurably "
        f"below the best's, paired by seed; its criterion {offline[CRITERION][0]:.3g} ± {offline[CRITERION][1]:.2g}, "
        f"simulated return {offline['simulated_return'][0]:.3g}; the criterion predicts: {how})."
    )
    if simulated is not None and simulated is not offline:
        gain = paired_difference(simulated["per_seed"]["simulated_return"], offline["per_seed"]["simulated_return"])
        text += (
            f" The simulator would have chosen {label(simulated)} (simulated return "
            f"{simulated['simulated_return'][0]:.3g}; against the offline pick {describe(gain, '{:+.3g}')} over "
            f"{seeds_phrase(gain, 'paired ')}, {judge(gain, 'higher')})."
        )
    elif simulated is not None:
        text += " The simulator would have chosen the same."
    return text
