"""The comparison's numbers per variant (mean ± std over seeds), its Markdown table and a verdict computed from them
(paper, Table "results" and Appendix "Compute savings"; cells come from :func:`mopo.compare.run_cell` with the
``reach_*`` fields of :func:`mopo.compare.reach` added).
"""

from __future__ import annotations

from typing import Any

import numpy as np


def _stats(values: list[float | None]) -> tuple[float, float]:
    """Mean and std over the finite values (NaN, NaN when there is none)."""
    array = np.array([np.nan if v is None else v for v in values], dtype=float)
    finite = array[np.isfinite(array)]
    return (float(finite.mean()), float(finite.std())) if len(finite) else (float("nan"), float("nan"))


def summarize(cells: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per variant, in the cells' order; the first variant is the reference.

    Mean ± std fields are ``(mean, std)`` pairs over the seeds (over the seeds that reached the reference's
    accuracy for ``reach_*``); ``reached`` counts those seeds.
    """
    variants = list(dict.fromkeys(cell["variant"] for cell in cells))
    reference_steps = _stats([c["rollout_steps"] for c in cells if c["variant"] == variants[0]])[0]
    rows = []
    for name in variants:
        runs = [cell for cell in cells if cell["variant"] == name]
        steps = _stats([r["rollout_steps"] for r in runs])[0]
        first = runs[0]
        rows.append(
            {
                "variant": name,
                "seeds": len(runs),
                "mode": first["mode"],
                "h_max": first["h_max"],
                "horizon": first["horizon"],
                "long_horizon": first["long_horizon"],
                "threshold": first.get("threshold"),
                "anchor": first.get("anchor"),
                **{key: _stats([r[key] for r in runs]) for key in ("rmse_short", "rmse_long", "final_val_rmse")},
                "rollout_steps": steps,
                "delta_steps_pct": 100.0 * (steps / reference_steps - 1.0),
                "flops": _stats([r["flops"] for r in runs])[0],
                "main_rollout_length": _stats([r["main_rollout_length"] for r in runs])[0],
                **{key: _stats([r[key] for r in runs]) for key in ("reach_steps", "reach_flops", "reach_wall_s")},
                "reached": int(sum(np.isfinite(r["reach_steps"]) for r in runs)),
                "wall_s": _stats([r["wall_s"] for r in runs]),
            }
        )
    return rows


def _pm(pair: tuple[float, float], fmt: str = "{:.3f}", scale: float = 1.0) -> str:
    mean, std = pair
    if not np.isfinite(mean):
        return "n/a"
    return f"{fmt.format(mean * scale)} ± {fmt.format(std * scale)}"


def markdown_table(summary: list[dict[str, Any]]) -> str:
    """The paper's Table "results" with the compute to reach the reference's accuracy (Appendix "Compute savings")."""
    reference = summary[0]["variant"]
    horizon, long = summary[0]["horizon"], summary[0]["long_horizon"]
    lines = [
        f"| variant | seeds | {horizon}-step RMSE | {long}-step RMSE | cum. rollout steps | Δ steps vs {reference} | "
        "mean rollout length, main phase | steps to ref. RMSE (reached) | FLOPs to ref. RMSE [TFLOP] | "
        "wall to ref. RMSE [s] | total wall [s] |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in summary:
        delta = "—" if row["variant"] == reference else f"{row['delta_steps_pct']:+.0f}%"
        length = row["main_rollout_length"]
        lines.append(
            f"| {row['variant']} | {row['seeds']} | {_pm(row['rmse_short'])} | {_pm(row['rmse_long'])} | "
            f"{row['rollout_steps']:,.0f} | {delta} | {'n/a' if not np.isfinite(length) else f'{length:.1f}'} | "
            f"{_pm(row['reach_steps'], '{:,.0f}')} ({row['reached']}/{row['seeds']}) | "
            f"{_pm(row['reach_flops'], '{:.3g}', 1e-12)} | {_pm(row['reach_wall_s'], '{:.0f}')} | "
            f"{_pm(row['wall_s'], '{:.0f}')} |"
        )
    notes = (
        f"RMSE in z-scored units on validation data, mean over the forecast steps; mean ± std over seeds. "
        f"'to ref. RMSE' is the first validation at or below {reference}'s final {horizon}-step validation RMSE of "
        "the same seed (mean ± std over the seeds that reached it)."
    )
    return "\n".join(lines) + "\n\n" + notes + "\n"


ENGAGED_FRACTION = 0.99
"""Truncation counts as engaged when the main phase's mean executed rollout length is below this fraction of h_max."""


def _change(value: float, reference: float, less: str, more: str) -> str:
    """``"62% fewer"`` / ``"15% more"`` of ``value`` against ``reference``."""
    change = 100.0 * (value / reference - 1.0)
    return f"{abs(change):.0f}% {less if change < 0 else more}"


def _variant_verdict(row: dict[str, Any], reference: dict[str, Any]) -> str:
    name, ref = row["variant"], reference["variant"]
    parts = []
    length, h_max = row["main_rollout_length"], row["h_max"]
    if row["mode"] == "adaptive" and np.isfinite(length):
        # Engaged means it saved compute, not that one rollout somewhere stopped a step early: at least 1% of the
        # main phase's rollout steps (Ant quick: 2 of 1,625 steps, mean length 31.98, counts as not engaged).
        if length < ENGAGED_FRACTION * h_max:
            parts.append(
                f"{name}: truncation engaged (mean executed rollout length {length:.1f} of h_max {h_max} steps "
                f"in the main phase; {row['rollout_steps']:,.0f} cumulative rollout steps against {ref}'s "
                f"{reference['rollout_steps']:,.0f}, {row['delta_steps_pct']:+.0f}%)."
            )
        else:
            parts.append(
                f"{name}: truncation did not engage (mean executed rollout length {length:.2f} of h_max {h_max} "
                f"steps in the main phase; {row['rollout_steps']:,.0f} cumulative rollout steps against {ref}'s "
                f"{reference['rollout_steps']:,.0f})."
            )
    else:
        parts.append(
            f"{name} ({row['mode']}): {row['rollout_steps']:,.0f} cumulative rollout steps against "
            f"{ref}'s {reference['rollout_steps']:,.0f} ({row['delta_steps_pct']:+.0f}%)."
        )
    target = reference["final_val_rmse"][0]
    if row["reached"] == 0:
        parts.append(
            f"It did not reach {ref}'s final validation RMSE ({target:.3f}) in "
            + (f"any of its {row['seeds']} seeds." if row["seeds"] > 1 else "its one seed.")
        )
    else:
        parts.append(
            f"It reached {ref}'s final validation RMSE ({target:.3f}) in {row['reached']}/{row['seeds']} seeds, with "
            f"{_change(row['reach_steps'][0], reference['reach_steps'][0], 'fewer', 'more')} rollout steps "
            f"({row['reach_steps'][0]:,.0f} against {reference['reach_steps'][0]:,.0f}), "
            f"{_change(row['reach_flops'][0], reference['reach_flops'][0], 'fewer', 'more')} FLOPs and "
            f"{_change(row['reach_wall_s'][0], reference['reach_wall_s'][0], 'less', 'more')} wall time."
        )
    parts.append(_accuracy(row, reference, "rmse_short", row["horizon"]))
    if np.isfinite(row["rmse_long"][0]) and np.isfinite(reference["rmse_long"][0]):
        parts.append(_accuracy(row, reference, "rmse_long", row["long_horizon"]))
    return " ".join(parts)


def _accuracy(row: dict[str, Any], reference: dict[str, Any], key: str, steps: int) -> str:
    (mean, std), (ref_mean, ref_std) = row[key], reference[key]
    if mean == ref_mean:
        judgement = "the same"
    elif row["seeds"] > 1 and abs(mean - ref_mean) <= max(std, ref_std):
        judgement = "equal within one std over seeds"
    else:
        judgement = "better (lower)" if mean < ref_mean else "worse (higher)"
    return (
        f"Final {steps}-step RMSE {mean:.3f} ± {std:.3f} against {ref_mean:.3f} ± {ref_std:.3f} "
        f"({100.0 * (mean / ref_mean - 1.0):+.1f}%, {judgement})."
    )


def verdict(summary: list[dict[str, Any]]) -> str:
    """One paragraph, computed from :func:`summarize`'s rows, on every variant against the reference (the first):
    whether truncation engaged, the compute it took to reach the reference's accuracy and its final accuracy."""
    if len(summary) < 2:
        return f"Only {summary[0]['variant']} was run; there is nothing to compare it with."
    return " ".join(_variant_verdict(row, summary[0]) for row in summary[1:])
