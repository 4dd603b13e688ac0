"""Tables and plots of a λ sweep (paper, Appendix C, Fig. "MOPO λ"), and the world-model comparison's section of
the pipeline report (:func:`comparison_section`).

Inputs are the sweep's cell records (one per (λ, seed), see :func:`mopo.sweep.run_cell`) and each cell's
``metrics.jsonl``; outputs, all written atomically into the sweep folder:

- ``sweep.csv``: one row per cell (with the derived columns of :func:`mopo.sweep_summary.cell_row`);
- ``sweep.md``: mean ± std over seeds per (λ, κ) with the behaviour policy's checkpoint measured as the offline
  policy, the data's own continuation on the starts where it is complete (:mod:`mopo.yardstick`), then the
  decision: where imagination and simulation separate, the λ an offline rule picks beside the simulator's pick,
  and the verdict (:mod:`mopo.sweep_summary`);
- ``sweep_summary.json``: the same numbers, picks and verdict as data;
- ``returns_over_lambda.png``: imagined vs simulated return over λ (mean ± std over seeds);
- ``gap_over_lambda.png``: imagined − simulated return over λ;
- ``uncertainty_over_lambda.png``: mean epistemic uncertainty u along the imagined rollouts over λ;
- ``curves_over_iterations.png``: imagined and simulated return (same starts, same horizon) over PPO
  iterations, one colour per (λ, κ), mean over seeds with a ± std band — the two curves of the paper's figure;
- ``episodes_over_iterations.png``: the imagined training episodes' length and the range guard's share of their
  ends over imagined env-steps (:mod:`mopo.episode_figures`).
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from mopo.episode_figures import sweep_episode_figure
from mopo.lambda_rule import criterion_prediction, pick_offline, pick_simulated
from mopo.sweep_summary import (
    behaviour_note,
    cell_row,
    continuation_note,
    continuation_table,
    iteration_curves,
    markdown_table,
    separation_iteration,
    summarize,
    verdict,
)
from worldmodel.io import atomic_write, atomic_write_json, atomic_write_text

COLUMNS = (
    "penalty_lambda",
    "seed",
    "imagined_return",
    "imagined_penalized_return",
    "simulated_return",
    "gap",
    "gap_penalized",
    "uncertainty_mean",
    "u_ratio",
    "imagined_episode_length",
    "simulated_episode_length",
    "state_rmse_mean",
    "behaviour_return",
    "behaviour_imagined_return",
    "improvement",
    "data_complete_starts",
    "data_starts",
    "data_return",
    "data_behaviour_return",
    "data_offline_return",
    "data_improvement",
    "offline_return",
    "confident_return",
    "selected_iteration",
    "hindsight_iteration",
    "regret",
    "truncate_kappa",
    "uncertainty",
    "iterations",
    "run_dir",
)


def _by_lambda(cells: list[dict[str, Any]], key: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    lambdas = np.array(sorted({cell["penalty_lambda"] for cell in cells}))
    groups = [[cell_row(cell)[key] for cell in cells if cell["penalty_lambda"] == value] for value in lambdas]
    values = [np.asarray([v if v is not None else np.nan for v in group], dtype=float) for group in groups]
    return lambdas, np.array([np.nanmean(v) for v in values]), np.array([np.nanstd(v) for v in values])


def sweep_decision(cells: list[dict[str, Any]]) -> dict[str, Any]:
    """The summary rows, separation iterations, both λ picks and the verdict (:mod:`mopo.sweep_summary`)."""
    summary = summarize(cells)
    curves = iteration_curves(cells)
    separation = {
        key: separation_iteration(c["steps"], c["imagined"].mean(axis=0), c["simulated"].mean(axis=0))
        for key, c in curves.items()
    }
    offline, simulated = pick_offline(summary), pick_simulated(summary)
    prediction = criterion_prediction(summary)
    recommended = offline is not None and prediction["predicts"]  # no recommendation from a criterion that fails
    return {
        "summary": summary,
        "separation": separation,
        "criterion_prediction": prediction,
        "offline_pick": (offline["penalty_lambda"], offline["truncate_kappa"]) if recommended else None,
        "simulator_pick": None if simulated is None else (simulated["penalty_lambda"], simulated["truncate_kappa"]),
        "verdict": verdict(summary),
    }


def sweep_table(cells: list[dict[str, Any]], decision: dict[str, Any] | None = None) -> str:
    """Markdown: the per-(λ, κ) table with its notes, the data's continuation on its complete starts with its note,
    then the verdict paragraph."""
    decision = decision or sweep_decision(cells)
    table = markdown_table(decision["summary"], decision["separation"], behaviour_note(cells))
    continuation = continuation_table(decision["summary"], continuation_note(cells))
    heading = "On the starts whose continuation is complete in the data:"
    return f"{table}\n{heading}\n\n{continuation}\n**Verdict.** {decision['verdict']}\n"


def sweep_csv(cells: list[dict[str, Any]]) -> str:
    """CSV text with one row per cell."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=COLUMNS, extrasaction="ignore")
    writer.writeheader()
    for cell in sorted(cells, key=lambda c: (c.get("truncate_kappa") or 0.0, c["penalty_lambda"], c["seed"])):
        writer.writerow(cell_row(cell))
    return buffer.getvalue()


def _save(figure: Figure, path: Path) -> Path:
    figure.tight_layout()
    return atomic_write(path, lambda tmp: figure.savefig(tmp, format="png", dpi=120))


def _over_lambda(cells: list[dict[str, Any]], series: list[tuple[str, str]], ylabel: str, path: Path) -> Path:
    figure = Figure(figsize=(6, 4))
    axis = figure.subplots()
    for key, label in series:
        lambdas, mean, std = _by_lambda(cells, key)
        axis.errorbar(lambdas, mean, yerr=std, marker="o", capsize=3, label=label)
    axis.set_xscale("symlog", linthresh=0.5)
    axis.set(xlabel="uncertainty penalty λ", ylabel=ylabel)
    axis.grid(alpha=0.3)
    axis.legend(fontsize=8)
    return _save(figure, path)


def plot_curves(cells: list[dict[str, Any]], path: Path) -> Path:
    """Imagined and simulated return over PPO iterations per (λ, κ), mean over seeds with a ± std band, from the
    periodic simulator evaluations."""
    figure = Figure(figsize=(7, 4.5))
    axis = figure.subplots()
    for index, ((value, kappa), curve) in enumerate(iteration_curves(cells).items()):
        colour = f"C{index % 10}"
        name = f"λ={value:g}" + (f", κ={kappa:g}" if kappa is not None else "")
        for key, style in (("imagined", "--"), ("simulated", "-")):
            mean, std = curve[key].mean(axis=0), curve[key].std(axis=0)
            axis.plot(curve["steps"], mean, style, color=colour, marker=".", label=f"{name} {key}")
            axis.fill_between(curve["steps"], mean - std, mean + std, color=colour, alpha=0.15, linewidth=0)
    axis.set(xlabel="PPO iteration", ylabel="return over the evaluation horizon")
    axis.grid(alpha=0.3)
    axis.legend(fontsize=7, ncol=2)
    return _save(figure, path)


def write_sweep_report(folder: str | Path, cells: list[dict[str, Any]]) -> dict[str, str]:
    """Writes the CSV, the Markdown table with the decision, its JSON and the four plots; returns their paths."""
    folder = Path(folder)
    decision = sweep_decision(cells)
    as_data = {**decision, "separation": [[*key, it] for key, it in decision["separation"].items()]}
    written = {
        "csv": atomic_write_text(folder / "sweep.csv", sweep_csv(cells)),
        "table": atomic_write_text(folder / "sweep.md", sweep_table(cells, decision)),
        "summary": atomic_write_json(folder / "sweep_summary.json", as_data),
        "returns": _over_lambda(
            cells,
            [
                ("imagined_return", "imagined"),
                ("imagined_penalized_return", "imagined − λ·u"),
                ("simulated_return", "simulated"),
            ],
            "return over the evaluation horizon",
            folder / "returns_over_lambda.png",
        ),
        "gap": _over_lambda(cells, [("gap", "imagined − simulated")], "return gap", folder / "gap_over_lambda.png"),
        "uncertainty": _over_lambda(
            cells,
            [("u_ratio", "mean u/u_ref (imagined)")],
            "epistemic uncertainty / u_ref",
            folder / "uncertainty_over_lambda.png",
        ),
        "curves": plot_curves(cells, folder / "curves_over_iterations.png"),
        "episodes": sweep_episode_figure(cells, folder / "episodes_over_iterations.png"),
    }
    return {name: str(path) for name, path in written.items() if path is not None}


def comparison_section(comparison: dict[str, Any], plots: list[str]) -> list[str]:
    """Markdown lines of the pipeline report's first section: the comparison table, its verdict and its figures.

    Args:
        comparison: :func:`mopo.compare.compare_cells`'s result (``summary``, ``table``, ``verdict``).
        plots: File names of the comparison figures beside ``report.md``.
    """
    summary = comparison["summary"]
    names = " and ".join(f"`{row['variant']}`" for row in summary)
    seeds = summary[0]["seeds"]
    return [
        "## World-model comparison",
        "",
        f"{names} trained on the same data with the same seed{'s' if seeds > 1 else ''} ({seeds}); "
        f"`{summary[0]['variant']}` is the reference.",
        "",
        comparison["table"].rstrip(),
        "",
        f"**Verdict.** {comparison['verdict']}",
        "",
        *[f"![{Path(name).stem}]({name})" for name in plots],
        "",
    ]
