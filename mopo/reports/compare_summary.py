"""The comparison's numbers per variant, each variant set against the reference seed by seed, its Markdown tables and
a verdict computed from them (paper, Table "results" and Appendix "Compute savings"; cells come from
:func:`mopo.experiments.compare.run_cell` with the ``reach_*`` fields of :func:`mopo.experiments.compare.reach` added).

Rules, stated once (the statistics are :mod:`mopo.evaluation.paired_stats`'):

- **Against the reference**: a variant's run is set against the reference's run of the same seed, as the mean over
  those seeds of ``variant / reference - 1`` with its 95 % t-interval; better, worse or no measurable difference is
  what the interval says (:func:`~mopo.evaluation.paired_stats.judge`), and one seed allows no comparison.
- **Truncation engaged** (adaptive variants): per seed, the share of the main phase's rollout steps truncation saved,
  ``1 - mean executed rollout length / h_max``. "Engaged" only when that share's interval over seeds lies above 0;
  "did not engage" when every main-phase rollout of every seed ran to h_max; otherwise the share and its interval
  are given without a label.
- **Compute to reach the reference's accuracy** (``reach_*``, each seed against its own reference seed's final
  validation RMSE): paired over the seeds where both runs reached it, with their count. A seed where the variant never
  reached it has no such number; its cost is more than its whole run, by an unknown amount. Leaving it out without a
  word would keep only the seeds that did well, and putting its total in would invent a number; so the saving is
  computed over the seeds where both have it, the seeds that did not reach are counted, and the saving gets a
  better/worse verdict only when the variant reached the accuracy in every seed.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mopo.evaluation.paired_stats import CONFIDENCE, Interval, describe, judge, paired_relative, t_interval

PAIRED = ("rmse_short", "rmse_long", "rollout_steps", "flops", "wall_s", "reach_steps", "reach_flops", "reach_wall_s")
"""The per-seed numbers a variant's row sets against the reference's of the same seed (``paired``)."""


def _stats(values: list[float | None]) -> tuple[float, float]:
    """Mean and std over the finite values (NaN, NaN when there is none)."""
    array = np.array([np.nan if v is None else v for v in values], dtype=float)
    finite = array[np.isfinite(array)]
    return (float(finite.mean()), float(finite.std())) if len(finite) else (float("nan"), float("nan"))


def _by_seed(runs: list[dict[str, Any]], key: str) -> dict[int, float | None]:
    return {run["seed"]: run[key] for run in runs}


def truncation_saved(runs: list[dict[str, Any]]) -> Interval:
    """Mean over seeds of the share of main-phase rollout steps truncation saved, ``1 - length / h_max``."""
    return t_interval(
        [1.0 - run["main_rollout_length"] / run["h_max"] for run in runs if run["main_rollout_length"] is not None]
    )


def against(runs: list[dict[str, Any]], reference_runs: list[dict[str, Any]]) -> dict[str, Interval]:
    """Each key of :data:`PAIRED`: :func:`~mopo.evaluation.paired_stats.paired_relative` of ``runs`` against
    ``reference_runs``, seed by seed."""
    return {key: paired_relative(_by_seed(runs, key), _by_seed(reference_runs, key)) for key in PAIRED}


def summarize(cells: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per variant, in the cells' order; the first variant is the reference.

    Mean ± std fields are ``(mean, std)`` pairs over the variant's own seeds (over the seeds that reached the
    reference's accuracy for ``reach_*``); ``reached`` counts those seeds. ``truncation_saved`` is
    :func:`truncation_saved`'s interval and ``paired`` is :func:`against` the reference (empty for the reference).
    """
    variants = list(dict.fromkeys(cell["variant"] for cell in cells))
    reference_runs = [cell for cell in cells if cell["variant"] == variants[0]]
    rows = []
    for name in variants:
        runs = [cell for cell in cells if cell["variant"] == name]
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
                "rollout_steps": _stats([r["rollout_steps"] for r in runs])[0],
                "flops": _stats([r["flops"] for r in runs])[0],
                "main_rollout_length": _stats([r["main_rollout_length"] for r in runs])[0],
                **{key: _stats([r[key] for r in runs]) for key in ("reach_steps", "reach_flops", "reach_wall_s")},
                "reached": int(sum(np.isfinite(r["reach_steps"]) for r in runs)),
                "wall_s": _stats([r["wall_s"] for r in runs]),
                "truncation_saved": truncation_saved(runs),
                "paired": {} if name == variants[0] else against(runs, reference_runs),
            }
        )
    return rows


def _pm(pair: tuple[float, float], fmt: str = "{:.3f}", scale: float = 1.0) -> str:
    mean, std = pair
    if not np.isfinite(mean):
        return "n/a"
    return f"{fmt.format(mean * scale)} ± {fmt.format(std * scale)}"


def _percent(interval: Interval, digits: int = 0, sign: str = "+") -> str:
    return describe(interval, f"{{:{sign}.{digits}f}}", 100.0, "%")


def markdown_table(summary: list[dict[str, Any]]) -> str:
    """The paper's Table "results" with the compute to reach the reference's accuracy (Appendix "Compute savings"),
    then every variant against the reference, paired by seed."""
    reference = summary[0]["variant"]
    horizon, long = summary[0]["horizon"], summary[0]["long_horizon"]
    lines = [
        f"| variant | seeds | {horizon}-step RMSE | {long}-step RMSE | cum. rollout steps | "
        "mean rollout length, main phase | steps to ref. RMSE (reached) | FLOPs to ref. RMSE [TFLOP] | "
        "wall to ref. RMSE [s] | total wall [s] |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in summary:
        length = row["main_rollout_length"]
        lines.append(
            f"| {row['variant']} | {row['seeds']} | {_pm(row['rmse_short'])} | {_pm(row['rmse_long'])} | "
            f"{row['rollout_steps']:,.0f} | {'n/a' if not np.isfinite(length) else f'{length:.1f}'} | "
            f"{_pm(row['reach_steps'], '{:,.0f}')} ({row['reached']}/{row['seeds']}) | "
            f"{_pm(row['reach_flops'], '{:.3g}', 1e-12)} | {_pm(row['reach_wall_s'], '{:.0f}')} | "
            f"{_pm(row['wall_s'], '{:.0f}')} |"
        )
    lines += [
        "",
        f"| variant vs {reference} | paired seeds | {horizon}-step RMSE | {long}-step RMSE | cum. rollout steps | "
        "truncation saved, main phase | steps to ref. RMSE (paired) | FLOPs to ref. RMSE | wall to ref. RMSE | "
        "total wall |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in summary[1:]:
        paired = row["paired"]
        saved = _percent(row["truncation_saved"], sign="") if row["mode"] == "adaptive" else "—"
        lines.append(
            f"| {row['variant']} | {paired['rollout_steps']['seeds']} | {_percent(paired['rmse_short'], 1)} | "
            f"{_percent(paired['rmse_long'], 1)} | {_percent(paired['rollout_steps'])} | {saved} | "
            f"{_percent(paired['reach_steps'])} ({paired['reach_steps']['seeds']}/{row['seeds']}) | "
            f"{_percent(paired['reach_flops'])} | {_percent(paired['reach_wall_s'])} | {_percent(paired['wall_s'])} |"
        )
    notes = (
        f"RMSE in z-scored units on validation data, mean over the forecast steps; first table: mean ± std over "
        f"each variant's seeds. 'to ref. RMSE' is the first validation at or below {reference}'s final "
        f"{horizon}-step validation RMSE of the same seed (first table: mean ± std over the seeds that reached it). "
        f"Second table: per seed, variant / {reference} - 1 on the same seed, then the mean over the seeds both have "
        f"with its {100 * CONFIDENCE:.0f}% t-interval ('to ref. RMSE': over the seeds where both reached it, their "
        "count in brackets); 'truncation saved' is 1 - mean executed rollout length / h_max of the main phase, mean "
        "and interval over seeds."
    )
    return "\n".join(lines) + "\n\n" + notes + "\n"


def _paired_seeds(interval: Interval) -> str:
    return f"{interval['seeds']} paired seed{'s' if interval['seeds'] != 1 else ''}"


def _engagement(row: dict[str, Any]) -> str:
    """The adaptive variant's truncation sentence (module docstring, "Truncation engaged")."""
    name, saved, h_max = row["variant"], row["truncation_saved"], row["h_max"]
    how = (
        f"mean executed rollout length {row['main_rollout_length']:.2f} of h_max {h_max} in the main phase, "
        f"{saved['seeds']} seed{'s' if saved['seeds'] != 1 else ''}"
    )
    if saved["seeds"] == 0:
        return f"{name}: no main phase, so nothing to say about truncation."
    if saved["mean"] == 0.0:  # no seed's share is below 0, so a mean of 0 is every seed at h_max
        return f"{name}: truncation did not engage (every main-phase rollout ran to h_max {h_max} in every seed)."
    share = _percent(saved, 1, sign="")
    if judge(saved, "higher") == "better":  # above 0: better than no truncation
        return f"{name}: truncation engaged, saving {share} of the main phase's rollout steps ({how})."
    if saved["seeds"] == 1:
        return f"{name}: truncation saved {share} of the main phase's rollout steps ({how})."
    return (
        f"{name}: truncation saved {share} of the main phase's rollout steps, not measurably more than none "
        f"(the interval includes 0; {how})."
    )


def _variant_verdict(row: dict[str, Any], reference: dict[str, Any]) -> str:
    name, ref, paired = row["variant"], reference["variant"], row["paired"]
    steps = paired["rollout_steps"]
    adaptive = row["mode"] == "adaptive"
    parts = [_engagement(row)] if adaptive else []
    parts.append(
        ("Cumulative" if adaptive else f"{name} ({row['mode']}): cumulative")
        + f" rollout steps {row['rollout_steps']:,.0f} against {ref}'s {reference['rollout_steps']:,.0f}: "
        f"{_percent(steps)} over {_paired_seeds(steps)}, {judge(steps, 'lower')}."
    )
    parts.append(_reach_sentence(row, reference))
    parts.append(_accuracy(row, reference, "rmse_short", row["horizon"]))
    if paired["rmse_long"]["seeds"]:
        parts.append(_accuracy(row, reference, "rmse_long", row["long_horizon"]))
    return " ".join(parts)


def _reach_sentence(row: dict[str, Any], reference: dict[str, Any]) -> str:
    """Compute to the reference's accuracy (module docstring): paired over the seeds where both reached it."""
    ref, paired, seeds = reference["variant"], row["paired"], row["seeds"]
    target = f"{ref}'s final validation RMSE (seed by seed; {reference['final_val_rmse'][0]:.3f} on average)"
    if row["reached"] == 0:
        return f"It did not reach {target} in " + (f"any of its {seeds} seeds." if seeds > 1 else "its one seed.")
    both = paired["reach_steps"]["seeds"]
    missed = seeds - row["reached"]

    def saving(key: str) -> str:
        return _percent(paired[key]) if missed else f"{_percent(paired[key])} ({judge(paired[key], 'lower')})"

    text = (
        f"It reached {target} in {row['reached']}/{seeds} seeds. To reach it, over the {both} seed"
        f"{'s' if both != 1 else ''} where both did: rollout steps {saving('reach_steps')}, FLOPs "
        f"{saving('reach_flops')}, wall time {saving('reach_wall_s')}."
    )
    if missed:
        text += f" No saving is claimed: {missed} of its {seeds} seeds did not reach it."
    return text


def _accuracy(row: dict[str, Any], reference: dict[str, Any], key: str, steps: int) -> str:
    (mean, std), (ref_mean, ref_std), paired = row[key], reference[key], row["paired"][key]
    return (
        f"Final {steps}-step RMSE {mean:.3f} ± {std:.3f} against {ref_mean:.3f} ± {ref_std:.3f}: "
        f"{_percent(paired, 1)} over {_paired_seeds(paired)}, {judge(paired, 'lower')}."
    )


def verdict(summary: list[dict[str, Any]]) -> str:
    """One paragraph, computed from :func:`summarize`'s rows, on every variant against the reference (the first):
    whether truncation engaged, the compute it took to reach the reference's accuracy and its final accuracy, each a
    paired comparison with its interval (module docstring)."""
    if len(summary) < 2:
        return f"Only {summary[0]['variant']} was run; there is nothing to compare it with."
    return " ".join(_variant_verdict(row, summary[0]) for row in summary[1:])
