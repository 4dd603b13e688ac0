"""A λ sweep's numbers as a decision aid (paper, Appendix C): per (λ, κ) mean ± std over seeds, the iteration where
imagination and simulation separate, the λ an offline rule picks beside the one the simulator would pick, and a
verdict computed from the numbers, its comparisons paired by seed (:mod:`mopo.paired_stats`).

Cells are :func:`mopo.sweep.run_cell`'s records; :func:`cell_row` derives what they do not hold directly:

- ``u_ratio``: mean u / u_ref along the imagined evaluation rollouts (dimensionless, 1 = u_ref);
- ``behaviour_return``, ``behaviour_imagined_return``: the behaviour policy's checkpoint evaluated by the cell's own
  final-evaluation config, in MuJoCo and in the world model (``yardstick``, :mod:`mopo.yardstick`);
  ``improvement`` = simulated - behaviour, two evaluations from the same starts; None where no checkpoint was
  evaluated (``behaviour_missing`` says why, and the table shows it);
- ``data_return``, ``data_offline_return``, ``data_behaviour_return``: on the starts whose continuation is complete in
  the data, the data's own continuation (recorded rewards) and the offline policy's and the checkpoint's MuJoCo
  returns from exactly those starts; ``data_improvement`` = offline - data's continuation; ``data_complete_starts``
  of ``data_starts``: how many;
- ``offline_return``, ``selected_iteration``, ``regret``: the offline checkpoint selection (:mod:`mopo.selection`);
  ``confident_return``: the selected checkpoint's criterion of the offline λ rule (:mod:`mopo.lambda_rule`).

Rules, stated once (intervals are 95 % t-intervals over seeds; "measurably" means the interval excludes 0):

- **Gap trend** (:func:`gap_trend`): the size of the gap |imagined - simulated| per cell against λ, Spearman's ρ
  with a permutation test that permutes λ within each seed (:func:`~mopo.paired_stats.permutation_trend`); it
  shrinks or grows only when |ρ| >= :data:`~mopo.paired_stats.TREND_MIN_RHO` and p <
  :data:`~mopo.paired_stats.TREND_LEVEL`, else there is no trend.
- **Against the behaviour policy**: ``improvement`` is already a paired difference (the checkpoint and the offline
  policy from the same starts, over the same horizon, by the same evaluator, per seed); a λ's policy beats the
  behaviour policy when its interval over seeds lies above 0. The data's continuation is not a yardstick of the
  verdict: it covers another subset of starts than the evaluation (the second table shows it on its own subset).
- **Separation** (:func:`separation_iteration`): the first simulator-evaluation iteration from which on the mean
  gap (imagined - simulated) exceeds :data:`SEPARATION_FRACTION` of |imagined| at every later evaluation.
- **Offline λ pick** (:mod:`mopo.lambda_rule`): ranks λ by the confident return (the unpenalized imagined return
  over the training starts where mean u <= u_ref; the penalized return falls with λ by construction), reports its
  Spearman ρ with the simulated return over the cells, and recommends a λ only where the criterion predicts.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from mopo.lambda_rule import label as _label
from mopo.lambda_rule import pick_sentence
from mopo.lambda_rule import seeds_phrase as _seeds
from mopo.paired_stats import (
    CONFIDENCE,
    TREND_LEVEL,
    TREND_MIN_RHO,
    Interval,
    Trend,
    describe,
    judge,
    permutation_trend,
    t_interval,
)
from worldmodel.metrics import read_jsonl

SEPARATION_FRACTION = 0.1
"""The gap counts as a separation above this fraction of |imagined return|."""

STATS = (
    "imagined_return",
    "imagined_penalized_return",
    "offline_return",
    "confident_return",
    "simulated_return",
    "gap",
    "u_ratio",
    "imagined_episode_length",
    "behaviour_return",
    "behaviour_imagined_return",
    "improvement",
    "selected_iteration",
    "regret",
    "data_return",
    "data_behaviour_return",
    "data_offline_return",
    "data_improvement",
)
"""The per-cell numbers summarized as mean ± std over seeds, and kept per seed for the paired comparisons."""
COUNTS = ("data_complete_starts", "data_starts")
"""The per-cell counts summed over a row's seeds."""


def cell_row(cell: dict[str, Any]) -> dict[str, Any]:
    """``cell`` with the derived columns of the module docstring (None where the cell lacks the inputs)."""
    yardstick = cell.get("yardstick") or {}
    data = yardstick.get("data") or {}
    selection = cell.get("selection") or {}
    u_ref, u_mean = cell.get("u_ref"), cell.get("uncertainty_mean")
    simulated, behaviour = cell.get("simulated_return"), yardstick.get("simulated_return")
    data_return, data_offline = data.get("data_return"), data.get("offline_simulated_return")
    return {
        **cell,
        "truncate_kappa": cell.get("truncate_kappa"),
        "u_ratio": u_mean / u_ref if u_ref and u_mean is not None else None,
        "behaviour_return": behaviour,
        "behaviour_imagined_return": yardstick.get("imagined_return"),
        "behaviour_missing": yardstick.get("missing", "not evaluated") if behaviour is None else None,
        "improvement": _difference(simulated, behaviour),
        "data_return": data_return,
        "data_behaviour_return": data.get("behaviour_simulated_return"),
        "data_offline_return": data_offline,
        "data_improvement": _difference(data_offline, data_return),
        "data_complete_starts": data.get("complete_starts"),
        "data_starts": data.get("starts"),
        "offline_return": selection.get("selected_offline_return"),
        "confident_return": selection.get("selected_confident_return"),
        "selected_iteration": selection.get("selected_iteration"),
        "hindsight_iteration": selection.get("hindsight_iteration"),
        "regret": selection.get("regret"),
    }


def _difference(value: float | None, reference: float | None) -> float | None:
    """``value - reference``, None where either is missing."""
    return None if value is None or reference is None else value - reference


def _stats(values: list[Any]) -> tuple[float, float]:
    """Mean and std over the finite values (NaN, NaN when there is none)."""
    array = np.array([np.nan if v is None else v for v in values], dtype=float)
    finite = array[np.isfinite(array)]
    return (float(finite.mean()), float(finite.std())) if len(finite) else (float("nan"), float("nan"))


def group_key(cell: dict[str, Any]) -> tuple[float, float | None]:
    """(λ, κ) of a cell; κ is None without uncertainty time-outs."""
    return cell["penalty_lambda"], cell.get("truncate_kappa")


def summarize(cells: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (λ, κ), sorted by κ then λ: ``penalty_lambda``, ``truncate_kappa``, ``seeds``, a ``(mean, std)``
    pair over the seeds for every key of :data:`STATS`, the sums over the seeds of :data:`COUNTS`,
    ``behaviour_missing`` (why a seed's checkpoint was not evaluated, None when every seed's was), and ``per_seed``:
    ``{key: {seed: value}}`` of :data:`STATS`."""
    rows = [cell_row(cell) for cell in cells]
    keys = sorted({group_key(row) for row in rows}, key=lambda k: (-np.inf if k[1] is None else k[1], k[0]))
    summary = []
    for key in keys:
        group = [row for row in rows if group_key(row) == key]
        stats = {name: _stats([row.get(name) for row in group]) for name in STATS}
        per_seed = {name: {row["seed"]: row.get(name) for row in group} for name in STATS}
        counts = {name: sum(row.get(name) or 0 for row in group) for name in COUNTS}
        missing = next((row["behaviour_missing"] for row in group if row["behaviour_missing"]), None)
        summary.append(
            {
                "penalty_lambda": key[0],
                "truncate_kappa": key[1],
                "seeds": len(group),
                **stats,
                **counts,
                "behaviour_missing": missing,
                "per_seed": per_seed,
            }
        )
    return summary


def iteration_curves(cells: list[dict[str, Any]]) -> dict[tuple[float, float | None], dict[str, np.ndarray]]:
    """Per (λ, κ): ``steps`` (T,) of the periodic simulator evaluations common to every seed's ``metrics.jsonl``
    and ``imagined`` / ``simulated`` (S, T) over the seeds that have them (groups without any are left out)."""
    curves = {}
    for key in sorted({group_key(cell) for cell in cells}, key=lambda k: (k[1] is not None, k[1] or 0.0, k[0])):
        runs = []
        for cell in (c for c in cells if group_key(c) == key):
            path = Path(cell["run_dir"]) / "metrics.jsonl"
            rows = [row for row in read_jsonl(path) if row.get("sim/return") is not None] if path.exists() else []
            if rows:
                runs.append({row["step"]: (row["sim/imagined_return"], row["sim/return"]) for row in rows})
        if not runs:
            continue
        steps = sorted(set.intersection(*(set(run) for run in runs)))
        values = np.array([[run[step] for step in steps] for run in runs], dtype=float).reshape(len(runs), -1, 2)
        curves[key] = {"steps": np.array(steps), "imagined": values[..., 0], "simulated": values[..., 1]}
    return curves


def separation_iteration(
    steps: np.ndarray, imagined: np.ndarray, simulated: np.ndarray, fraction: float = SEPARATION_FRACTION
) -> int | None:
    """The first of ``steps`` (T,) from which on ``imagined - simulated`` (T,) exceeds ``fraction * |imagined|`` at
    every later step; None when the last step does not."""
    separated = (imagined - simulated) > fraction * np.abs(imagined)
    if len(separated) == 0 or not separated[-1]:
        return None
    last_below = np.flatnonzero(~separated)
    return int(steps[last_below[-1] + 1 if len(last_below) else 0])


def _seed_interval(row: dict[str, Any], key: str) -> Interval:
    return t_interval(list(row["per_seed"][key].values()))


def gap_trend(rows: list[dict[str, Any]]) -> Trend:
    """The gap rule of the module docstring over ``rows`` (one κ): |gap| of every cell against its λ, λ permuted within
    each seed. The claim is about the size of the mismatch: a negative gap (pessimistic imagination) shrinking towards
    0 is a shrinking gap."""
    cells = [
        (row["penalty_lambda"], seed, abs(gap))
        for row in rows
        for seed, gap in row["per_seed"]["gap"].items()
        if gap is not None and np.isfinite(gap)
    ]
    lambdas, seeds, sizes = zip(*cells, strict=True) if cells else ((), (), ())
    return permutation_trend(lambdas, sizes, seeds)


def _gap_sentence(summary: list[dict[str, Any]]) -> str:
    parts = []
    for kappa in dict.fromkeys(row["truncate_kappa"] for row in summary):
        rows = [row for row in summary if row["truncate_kappa"] == kappa and np.isfinite(row["gap"][0])]
        where = f" (κ={kappa:g})" if kappa is not None else ""
        intervals = [_seed_interval(row, "gap") for row in rows]
        counts = {interval["seeds"] for interval in intervals}
        numbers = ", ".join(
            f"λ={row['penalty_lambda']:g}: {describe(interval)}"
            + ("" if len(counts) == 1 else f" ({_seeds(interval)})")
            for row, interval in zip(rows, intervals, strict=True)
        )
        over = f"over {_seeds(intervals[0])} at each λ" if len(counts) == 1 else "over seeds"
        if len(rows) < 2:
            parts.append(f"With one λ{where} there is no trend of the gap to judge ({numbers or 'no gap'}).")
            continue
        trend = gap_trend(rows)
        words = {"decreasing": "shrinks with λ", "increasing": "grows with λ", "no trend": "shows no trend over λ"}
        how = (
            f"exact over all {trend['arrangements']:,} arrangements"
            if trend["exact"]
            else f"{trend['arrangements']:,} seeded arrangements"
        )
        cells = sum(interval["seeds"] for interval in intervals)
        above = all(interval["low"] > 0 for interval in intervals)
        below = all(interval["high"] < 0 for interval in intervals)
        side = (
            " Imagination overestimates measurably at every λ (gap > 0)."
            if above
            else " Imagination underestimates measurably at every λ (gap < 0)."
            if below
            else ""
        )
        parts.append(
            f"The size of the imagined-to-simulated gap |gap|{where} {words[trend['verdict']]} (Spearman ρ = "
            f"{trend['rho']:+.2f} over {cells} cells of {len(rows)} λ values, permutation p = {trend['p_value']:.2g}, "
            f"λ permuted within each seed, {how}; a trend needs |ρ| ≥ {TREND_MIN_RHO:g} and p < {TREND_LEVEL:g}; "
            f"mean gap with its {100 * CONFIDENCE:.0f}% t-interval {over}: {numbers}).{side}"
        )
    return " ".join(parts)


def _behaviour_sentence(summary: list[dict[str, Any]]) -> str:
    known = [row for row in summary if np.isfinite(row["improvement"][0])]
    if not known:
        reason = next((row["behaviour_missing"] for row in summary if row["behaviour_missing"]), "not evaluated")
        return f"The behaviour policy was not evaluated ({reason}), so no λ's offline policy is compared with it."
    intervals = {_label(row): _seed_interval(row, "improvement") for row in known}
    beats = [label for label, interval in intervals.items() if judge(interval, "higher") == "better"]
    yardstick = (
        "the behaviour policy's checkpoint, evaluated as the offline policy from the same starts (simulated - "
        f"behaviour per seed, {100 * CONFIDENCE:.0f}% t-interval"
    )
    if beats:
        names = ", ".join(
            f"{label} ({describe(intervals[label], '{:+.3g}')}, {_seeds(intervals[label])})" for label in beats
        )
        return f"The offline policy measurably beats {yardstick} above 0) at {names}."
    best = max(known, key=lambda row: row["improvement"][0])
    interval = intervals[_label(best)]
    return (
        f"No λ's offline policy measurably beats {yardstick}); the best is {_label(best)} with simulated - behaviour "
        f"= {describe(interval, '{:+.3g}')} over {_seeds(interval)}, {judge(interval, 'higher')}."
    )


def _regret_sentence(summary: list[dict[str, Any]]) -> str:
    regrets = [row["regret"][0] for row in summary if np.isfinite(row["regret"][0])]
    if not regrets:
        return ""
    worst = max((row for row in summary if np.isfinite(row["regret"][0])), key=lambda row: row["regret"][0])
    return (
        f"Choosing the checkpoint offline cost a mean regret of {np.mean(regrets):.3g} simulated return against the "
        f"best candidate in hindsight (largest at {_label(worst)}: {worst['regret'][0]:.3g})."
    )


def verdict(summary: list[dict[str, Any]]) -> str:
    """One paragraph from :func:`summarize`'s rows: whether the gap's size shrinks with λ (:func:`gap_trend`, with
    the mean gaps, their intervals and the gap's sign), whether any λ's offline policy measurably beats the
    behaviour policy, the offline λ pick beside the simulator's (paired by seed), and the cost of offline checkpoint
    selection."""
    parts = [_gap_sentence(summary), _behaviour_sentence(summary), pick_sentence(summary), _regret_sentence(summary)]
    return " ".join(part for part in parts if part)


def _pm(pair: tuple[float, float], fmt: str = "{:.4g}") -> str:
    mean, std = pair
    return "n/a" if not np.isfinite(mean) else f"{fmt.format(mean)} ± {fmt.format(std)}"


TABLE = (
    ("imagined_return", "imagined return"),
    ("imagined_penalized_return", "imagined − λ·u"),
    ("offline_return", "offline criterion"),
    ("confident_return", "confident return"),
    ("simulated_return", "simulated return"),
    ("gap", "gap (imagined − sim)"),
    ("u_ratio", "mean u/u_ref"),
    ("imagined_episode_length", "imagined length"),
    ("behaviour_return", "behaviour: simulated"),
    ("behaviour_imagined_return", "behaviour: imagined"),
    ("improvement", "sim − behaviour"),
    ("selected_iteration", "selected iteration"),
    ("regret", "selection regret"),
)
"""The Markdown table's columns after λ (and κ) and seeds."""
BEHAVIOUR_COLUMNS = ("behaviour_return", "behaviour_imagined_return", "improvement", "data_behaviour_return")
"""The columns that read the behaviour checkpoint: "no checkpoint" where it was not evaluated."""
CONTINUATION_TABLE = (
    ("data_return", "data's continuation"),
    ("data_behaviour_return", "behaviour: simulated"),
    ("data_offline_return", "offline policy: simulated"),
    ("data_improvement", "offline − data's continuation"),
)
"""The columns of the second table, on the starts whose continuation is complete in the data, after the count."""


def _yardsticks(cells: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [cell.get("yardstick") or {} for cell in cells]


def _span(values: set[int]) -> str:
    """``"32"`` or ``"16–32"``: one count, or the range of several."""
    return str(min(values)) if len(values) == 1 else f"{min(values)}–{max(values)}"


def behaviour_note(cells: list[dict[str, Any]]) -> str:
    """The main table's note on its behaviour columns, written from the cells' yardsticks (:mod:`mopo.yardstick`):
    which checkpoint, at which rsl-rl iteration, measured how; or why none was evaluated."""
    yardsticks = _yardsticks(cells)
    evaluated = [y for y in yardsticks if y.get("behaviour_policy")]
    missing = sorted({y.get("missing") or "not evaluated" for y in yardsticks if not y.get("behaviour_policy")})
    parts = []
    if evaluated:
        policies = dict.fromkeys((y["behaviour_policy"], y.get("iteration")) for y in evaluated)
        names = ", ".join(
            f"`{policy}`" + ("" if iteration is None else f" (rsl-rl iteration {iteration})")
            for policy, iteration in policies
        )
        starts, horizons = {y["starts"] for y in evaluated}, {y["horizon"] for y in evaluated}
        parts.append(
            f"Behaviour: the behaviour policy's checkpoint {names}, evaluated by each cell's own final-evaluation "
            f"config (the same evaluator, deterministic actions, the same {_span(starts)} held-out starts per seed, "
            f"{_span(horizons)} steps, world model and imagination with the cell's λ): simulated in MuJoCo, imagined "
            "in the world model. Sim − behaviour: the offline policy's MuJoCo return minus the checkpoint's, from the "
            f"same starts, per seed ({len(evaluated)} of {len(yardsticks)} cells)."
        )
    if missing:
        where = "" if not evaluated else f" in {len(yardsticks) - len(evaluated)} of {len(yardsticks)} cells"
        parts.append(
            f"Behaviour{where}: no checkpoint, not evaluated ({'; '.join(missing)}); its columns say so instead of "
            "taking a number from another source."
        )
    return " ".join(parts)


def continuation_note(cells: list[dict[str, Any]]) -> str:
    """The second table's note, written from the cells' yardsticks: what the data's continuation sums, on which
    starts, and what the policies' columns there are; or why the data gives none."""
    data = [y.get("data") or {} for y in _yardsticks(cells)]
    missing = sorted({d["missing"] for d in data if d.get("missing")})
    if missing and len(missing) == len(data):
        return f"The data's continuation: none ({'; '.join(missing)})."
    horizons = {y["horizon"] for y in _yardsticks(cells) if "horizon" in y}
    horizon = _span(horizons) if horizons else "the evaluation's"
    text = (
        f"The data's continuation: the sum of the dataset's recorded rewards over the {horizon} steps after each "
        "start, on the starts whose continuation is complete in the data (the segment holds those steps, or ends in "
        "a termination within them; segments cut at their cap are left out, which keeps the early terminations, so "
        "this subset leans low). Behaviour and offline policy: their MuJoCo returns from the same evaluations as "
        "the table above, averaged over exactly these starts. Complete starts: summed over the row's seeds; mean ± "
        "std over seeds."
    )
    if missing:
        text += f" Cells without it: {'; '.join(missing)}."
    return text


def _cell_text(row: dict[str, Any], key: str) -> str:
    if key in BEHAVIOUR_COLUMNS and not np.isfinite(row[key][0]) and row["behaviour_missing"]:
        return "no checkpoint"
    return _pm(row[key])


def _head(summary: list[dict[str, Any]], titles: list[str]) -> tuple[bool, list[str]]:
    with_kappa = any(row["truncate_kappa"] is not None for row in summary)
    head = ["λ", *(["κ"] if with_kappa else []), "seeds", *titles]
    return with_kappa, ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]


def _row_start(row: dict[str, Any], with_kappa: bool) -> list[str]:
    kappa = [] if not with_kappa else ["—" if row["truncate_kappa"] is None else f"{row['truncate_kappa']:g}"]
    return [f"{row['penalty_lambda']:g}", *kappa, str(row["seeds"])]


def markdown_table(
    summary: list[dict[str, Any]], separation: dict[tuple[float, float | None], int | None], behaviour: str = ""
) -> str:
    """One row per (λ, κ), mean ± std over seeds, with the separation iteration and the notes that define them;
    ``behaviour`` is the behaviour columns' note (:func:`behaviour_note`)."""
    with_kappa, lines = _head(summary, [*(title for _, title in TABLE), "separates at"])
    for row in summary:
        split = separation.get((row["penalty_lambda"], row["truncate_kappa"]))
        cells = [*_row_start(row, with_kappa), *(_cell_text(row, key) for key, _ in TABLE)]
        lines.append("| " + " | ".join([*cells, "—" if split is None else str(split)]) + " |")
    notes = (
        "Returns over the evaluation horizon from the held-out starts of the final simulator evaluation of the "
        "exported (offline-selected) policy; mean ± std over seeds. Offline criterion: that checkpoint's penalized "
        f"imagined return from training-split starts (what selected it). Confident return: its unpenalized imagined "
        "return over the training-split starts whose mean u is at most u_ref (the offline λ rule's criterion); u_ref "
        "and r_scale of every penalized number are the final world model's, resolved on the training split. "
        f"{behaviour} Selection regret: best "
        "simulated return over the candidates in hindsight minus the selected one's. Separates at: the first "
        "simulator-evaluation iteration from which on the mean gap exceeds "
        f"{100 * SEPARATION_FRACTION:.0f}% of |imagined return| (— : never)."
    )
    return "\n".join(lines) + "\n\n" + notes + "\n"


def continuation_table(summary: list[dict[str, Any]], note: str = "") -> str:
    """The second table: per (λ, κ), on the starts whose continuation is complete in the data, their count, the
    data's continuation and both policies' MuJoCo returns (mean ± std over seeds); ``note`` is
    :func:`continuation_note`."""
    titles = ["complete starts", *(title for _, title in CONTINUATION_TABLE)]
    with_kappa, lines = _head(summary, titles)
    for row in summary:
        count = f"{row['data_complete_starts']} of {row['data_starts']}"
        cells = [*_row_start(row, with_kappa), count, *(_cell_text(row, key) for key, _ in CONTINUATION_TABLE)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n\n" + note + "\n"
