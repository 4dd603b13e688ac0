"""The figures of a world-model comparison (paper, Fig. "fixed32_anchor2"): validation RMSE against cumulative
rollout steps and against FLOPs, per-step RMSE over the horizon at equal compute, the executed rollout length and
u over training iterations, and per-step u at the end of warm-up (the curve anchor@k reads its threshold from);
one curve per variant, seeds shaded."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from worldmodel.plots import Panel, plot_bands


def _series(rows: list[dict[str, Any]], x_key: str, y_key: str) -> tuple[np.ndarray, np.ndarray]:
    kept = [row for row in rows if row.get(y_key) is not None]
    return np.array([row[x_key] for row in kept], dtype=float), np.array([row[y_key] for row in kept], dtype=float)


def _by_variant(records: list[dict[str, Any]], curve: Callable[[dict[str, Any]], Any]) -> dict[str, list]:
    curves: dict[str, list] = {}
    for record in records:
        value = curve(record)
        curves.setdefault(record["variant"], [])
        if value is not None:
            curves[record["variant"]].append(value)
    return curves


def _curves(records: list[dict[str, Any]], run: dict[str, list[dict]], x_key: str, y_key: str) -> dict[str, list]:
    return _by_variant(records, lambda record: _series(run[record["run_dir"]], x_key, y_key))


def write_figures(records: list[dict[str, Any]], rows: dict[str, list[dict]], out: Path) -> dict[str, Path]:
    """The paper's comparison figures as PNGs in ``out``, each variant a mean over seeds with a ±1 std band:

    - ``compare_rmse_vs_compute.png``: validation RMSE over cumulative rollout steps and over FLOPs;
    - ``compare_step_rmse_equal_compute.png``: per-step validation RMSE at equal compute;
    - ``compare_schedule.png``: executed rollout length and validation epistemic u over iterations;
    - ``compare_warmup_uncertainty.png``: per-step u in the full-horizon warm-up (median over its iterations,
      the curve anchor@k reads its threshold from), with each adaptive variant's threshold.
    """
    run = {record["run_dir"]: rows[record["run_dir"]] for record in records}
    horizon = records[0]["horizon"]
    rmse_label = f"validation RMSE, mean over {horizon} steps"
    compute = [
        Panel(
            "cumulative rollout steps", rmse_label, _curves(records, run, "world_model/cumulative_rollout_steps", _VAL)
        ),
        Panel("training FLOPs", rmse_label, _curves(records, run, "world_model/cumulative_flops", _VAL)),
    ]
    budget = min(record["flops"] for record in records)
    caption = (
        f"Per-step validation RMSE at equal compute: each run at its first validation with at least "
        f"{budget:.3g} training FLOPs (the smallest final FLOPs among the runs)"
    )
    schedule = [
        Panel("iteration", "executed rollout length", _curves(records, run, "step", "world_model/rollout_length")),
        Panel(
            "iteration",
            "validation epistemic u (mean over steps)",
            _curves(records, run, "step", "world_model/val_epistemic_mean"),
            log_y=True,
        ),
    ]
    warm_caption = (
        "Per-step u at the end of warm-up (median over the full-horizon warm-up iterations); "
        "dotted: the adaptive threshold used"
    )
    return {
        "rmse_vs_compute": plot_bands(compute, out / "compare_rmse_vs_compute.png"),
        "step_rmse_equal_compute": plot_bands(
            [_equal_compute_panel(records, run, budget, horizon)], out / "compare_step_rmse_equal_compute.png", caption
        ),
        "schedule": plot_bands(schedule, out / "compare_schedule.png"),
        "warmup_uncertainty": plot_bands(
            [_warmup_panel(records, run, horizon)], out / "compare_warmup_uncertainty.png", warm_caption
        ),
    }


_VAL = "world_model/val_rmse_mean"


def _equal_compute_panel(
    records: list[dict[str, Any]], run: dict[str, list[dict]], budget: float, horizon: int
) -> Panel:
    """Per-step validation RMSE of each run at its first validation with at least ``budget`` training FLOPs."""
    steps = np.arange(1, horizon + 1)

    def at_budget(record: dict[str, Any]) -> tuple[np.ndarray, np.ndarray] | None:
        rows = run[record["run_dir"]]
        row = next((r for r in rows if r.get(_VAL) is not None and r["world_model/cumulative_flops"] >= budget), None)
        return None if row is None else (steps, np.array([row[f"world_model/val_rmse/step_{k:02d}"] for k in steps]))

    return Panel("forecast step", "validation RMSE (z-scored)", _by_variant(records, at_budget))


def _warmup_panel(records: list[dict[str, Any]], run: dict[str, list[dict]], horizon: int) -> Panel:
    """Per-step u over the full-horizon warm-up (median over its iterations) with each adaptive threshold."""
    steps = np.arange(1, horizon + 1)

    def warmup(record: dict[str, Any]) -> tuple[np.ndarray, np.ndarray] | None:
        table = [
            [row.get(f"world_model/train_epistemic/step_{k:02d}", np.nan) for k in steps]
            for row in run[record["run_dir"]]
            if row.get("world_model/phase") == 1
        ]
        return (steps, np.median(np.array(table, dtype=float), axis=0)) if table else None

    thresholds = {r["variant"]: (r["threshold"], _threshold_label(r)) for r in records if r["threshold"] is not None}
    return Panel(
        "forecast step", "epistemic u (train batches)", _by_variant(records, warmup), log_y=True, lines=thresholds
    )


def _threshold_label(record: dict[str, Any]) -> str:
    """``wm_adaptive_quick: threshold 0.0212 (anchor@2)``; a conformal T: ``... (conformal alpha=0.1, step 2)``."""
    if record.get("threshold_rule") == "conformal":
        rule = f"conformal alpha={record['alpha']:g}, step {record['anchor']}"
    else:
        rule = f"anchor@{record['anchor']}"
    return f"{record['variant']}: threshold {record['threshold']:.3g} ({rule})"
