"""Tables and plots of a λ sweep (paper, Appendix C, Fig. "MOPO λ"), and the world-model comparison's section of
the pipeline report (:func:`comparison_section`).

Inputs are the sweep's cell records (one per (λ, seed), see :func:`mopo.sweep.run_cell`) and each cell's
``metrics.jsonl``; outputs, all written atomically into the sweep folder:

- ``sweep.csv``: one row per cell;
- ``sweep.md``: mean ± std over seeds per λ;
- ``returns_over_lambda.png``: imagined vs simulated return over λ (mean ± std over seeds);
- ``gap_over_lambda.png``: imagined − simulated return over λ;
- ``uncertainty_over_lambda.png``: mean epistemic uncertainty u along the imagined rollouts over λ;
- ``curves_over_iterations.png``: imagined and simulated return (same starts, same horizon) over PPO
  iterations, one colour per λ — the two curves of the paper's figure from each run.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from worldmodel.io import atomic_write, atomic_write_text
from worldmodel.metrics import read_jsonl

COLUMNS = (
    "penalty_lambda",
    "seed",
    "imagined_return",
    "imagined_penalized_return",
    "simulated_return",
    "gap",
    "gap_penalized",
    "uncertainty_mean",
    "imagined_episode_length",
    "simulated_episode_length",
    "state_rmse_mean",
    "uncertainty",
    "iterations",
    "run_dir",
)
SUMMARY = (
    ("imagined_return", "imagined return"),
    ("imagined_penalized_return", "imagined return − λ·u"),
    ("simulated_return", "simulated return"),
    ("gap", "gap (imagined − sim)"),
    ("uncertainty_mean", "mean u"),
    ("imagined_episode_length", "imagined length"),
    ("simulated_episode_length", "sim length"),
)


def _by_lambda(cells: list[dict[str, Any]], key: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    lambdas = np.array(sorted({cell["penalty_lambda"] for cell in cells}))
    groups = [[cell[key] for cell in cells if cell["penalty_lambda"] == value] for value in lambdas]
    values = [np.asarray([v if v is not None else np.nan for v in group], dtype=float) for group in groups]
    return lambdas, np.array([np.nanmean(v) for v in values]), np.array([np.nanstd(v) for v in values])


def sweep_table(cells: list[dict[str, Any]]) -> str:
    """Markdown table: one row per λ, mean ± std over seeds of each summary column."""
    lambdas = sorted({cell["penalty_lambda"] for cell in cells})
    seeds = {value: sum(cell["penalty_lambda"] == value for cell in cells) for value in lambdas}
    header = "| λ | seeds | " + " | ".join(title for _, title in SUMMARY) + " |"
    lines = [header, "|" + "---|" * (len(SUMMARY) + 2)]
    stats = {key: _by_lambda(cells, key) for key, _ in SUMMARY}
    for index, value in enumerate(lambdas):
        row = [f"{stats[key][1][index]:.4g} ± {stats[key][2][index]:.2g}" for key, _ in SUMMARY]
        lines.append(f"| {value:g} | {seeds[value]} | " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def sweep_csv(cells: list[dict[str, Any]]) -> str:
    """CSV text with one row per cell."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=COLUMNS, extrasaction="ignore")
    writer.writeheader()
    for cell in sorted(cells, key=lambda c: (c["penalty_lambda"], c["seed"])):
        writer.writerow(cell)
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
    """Imagined and simulated return over PPO iterations per λ (mean over seeds), from the periodic evaluations."""
    figure = Figure(figsize=(7, 4.5))
    axis = figure.subplots()
    for index, value in enumerate(sorted({cell["penalty_lambda"] for cell in cells})):
        colour = f"C{index % 10}"
        curves: dict[str, list[np.ndarray]] = {"sim/imagined_return": [], "sim/return": []}
        steps = None
        for cell in (c for c in cells if c["penalty_lambda"] == value):
            metrics = Path(cell["run_dir"]) / "metrics.jsonl"
            rows = [row for row in read_jsonl(metrics) if row.get("sim/return") is not None] if metrics.exists() else []
            if not rows:
                continue
            steps = np.array([row["step"] for row in rows])
            for key in curves:
                curves[key].append(np.array([row[key] for row in rows], dtype=float))
        if steps is None:
            continue
        length = min(len(c) for c in curves["sim/return"])
        for key, style, label in (("sim/imagined_return", "--", "imagined"), ("sim/return", "-", "simulated")):
            mean = np.mean([c[:length] for c in curves[key]], axis=0)
            axis.plot(steps[:length], mean, style, color=colour, marker=".", label=f"λ={value:g} {label}")
    axis.set(xlabel="PPO iteration", ylabel="return over the evaluation horizon")
    axis.grid(alpha=0.3)
    axis.legend(fontsize=7, ncol=2)
    return _save(figure, path)


def write_sweep_report(folder: str | Path, cells: list[dict[str, Any]]) -> dict[str, str]:
    """Writes the CSV, the Markdown table and the four plots; returns their paths by name."""
    folder = Path(folder)
    written = {
        "csv": atomic_write_text(folder / "sweep.csv", sweep_csv(cells)),
        "table": atomic_write_text(folder / "sweep.md", sweep_table(cells)),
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
            [("uncertainty_mean", "mean u (imagined)")],
            "epistemic uncertainty",
            folder / "uncertainty_over_lambda.png",
        ),
        "curves": plot_curves(cells, folder / "curves_over_iterations.png"),
    }
    return {name: str(path) for name, path in written.items()}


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
