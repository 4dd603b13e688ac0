"""The sweep's decision aid on hand-made numbers: separation rule, λ picks, Spearman, verdict, table columns."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mopo.report import sweep_decision
from mopo.sweep_summary import markdown_table, pick_offline, pick_simulated, separation_iteration, spearman, summarize


def cell(penalty_lambda: float, seed: int, gap: float, offline: float, simulated: float, run_dir: str = "") -> dict:
    return {
        "penalty_lambda": penalty_lambda,
        "seed": seed,
        "run_dir": run_dir or f"/nonexistent/{penalty_lambda}_{seed}",
        "imagined_return": simulated + gap,
        "imagined_penalized_return": simulated + gap - penalty_lambda,
        "simulated_return": simulated,
        "gap": gap,
        "uncertainty_mean": 0.2,
        "u_ref": 0.4,
        "imagined_episode_length": 100.0,
        "behaviour": {"best_return_at_horizon": 10.0},
        "selection": {"selected_iteration": 4, "selected_offline_return": offline, "regret": 1.0},
    }


def test_separation_iteration_rule() -> None:
    steps = np.array([10, 20, 30, 40])
    imagined = np.array([10.0, 10.0, 10.0, 10.0])
    # gap above 10% of |imagined| from iteration 30 on (20 dips back below after 10 was above)
    assert separation_iteration(steps, imagined, np.array([8.0, 9.5, 8.0, 5.0])) == 30
    assert separation_iteration(steps, imagined, np.array([5.0, 5.0, 5.0, 5.0])) == 10  # separated throughout
    assert separation_iteration(steps, imagined, np.array([5.0, 5.0, 5.0, 9.5])) is None  # closes at the end
    assert separation_iteration(steps, imagined, np.array([9.5, 9.2, 9.1, 9.0])) is None  # 10% is not exceeded


def test_lambda_picks() -> None:
    cells = [
        cell(0.0, 0, 9.0, 5.0, 3.0),
        cell(0.0, 1, 9.0, 7.0, 3.0),  # λ=0: offline 6 ± 1
        cell(1.0, 0, 4.0, 5.5, 6.0),
        cell(1.0, 1, 4.0, 5.5, 8.0),  # λ=1: offline 5.5 ± 0, within one std of the best: the pick
        cell(2.0, 0, 1.0, 2.0, 9.0),
        cell(2.0, 1, 1.0, 2.0, 9.0),  # λ=2: offline 2, too far below; the simulator's best
    ]
    summary = summarize(cells)
    assert summary[0]["offline_return"] == pytest.approx((6.0, 1.0))
    assert pick_offline(summary)["penalty_lambda"] == 1.0
    assert pick_simulated(summary)["penalty_lambda"] == 2.0
    assert summary[0]["u_ratio"][0] == pytest.approx(0.5) and summary[0]["improvement"][0] == pytest.approx(-7.0)


def test_spearman() -> None:
    assert spearman(np.array([0.0, 1.0, 2.0]), np.array([9.0, 4.0, 1.0])) == pytest.approx(-1.0)
    assert spearman(np.array([0.0, 1.0, 2.0, 3.0]), np.array([1.0, 3.0, 2.0, 4.0])) == pytest.approx(0.8)
    assert np.isnan(spearman(np.array([0.0, 1.0]), np.array([2.0, 2.0])))


def test_verdict_shrinking_gap_and_a_policy_that_beats_the_behaviour() -> None:
    cells = [
        cell(lam, seed, gap, 5.0 - lam, sim) for lam, gap, sim in ((0.0, 9.0, 9.0), (1.0, 4.0, 14.0)) for seed in (0, 1)
    ]
    cells[3]["simulated_return"] = 16.0  # λ=1: improvement 5 ± 1 over the behaviour's 10
    text = sweep_decision(cells)["verdict"]
    assert "|gap| shrinks with λ (Spearman ρ = -1.00 over 2 λ values" in text
    assert "Imagination overestimates at every λ (gap > 0)." in text
    assert "λ=0: 9 ± 0" in text and "λ=1: 4 ± 0" in text
    assert "beats the behaviour policy by more than the seeds' std at λ=1 (+5 ± 1)." in text  # λ=0: -1, not listed
    assert "On this data pick λ=0" in text and "The simulator would have chosen λ=1" in text
    assert "mean regret of 1" in text


def test_verdict_judges_the_size_of_a_negative_gap() -> None:
    cells = [cell(lam, 0, gap, 1.0, 4.0) for lam, gap in ((0.0, -3.0), (1.0, -2.0), (5.0, -0.5))]
    text = sweep_decision(cells)["verdict"]
    assert "|gap| shrinks with λ (Spearman ρ = -1.00 over 3 λ values" in text  # -3 -> -0.5 is closer to sim
    assert "Imagination underestimates at every λ (gap < 0)." in text


def test_verdict_growing_gap_and_no_policy_better_than_the_behaviour() -> None:
    cells = [cell(lam, 0, gap, 1.0, 4.0) for lam, gap in ((0.0, 1.0), (1.0, 2.0), (5.0, 3.0))]
    text = sweep_decision(cells)["verdict"]
    assert "|gap| grows with λ (Spearman ρ = +1.00 over 3 λ values" in text
    assert "No λ's offline policy beats the behaviour policy by more than the seeds' std" in text
    assert "one seed" in text
    assert "On this data pick λ=5" in text  # equal offline criteria: the largest λ


def test_table_columns_and_curves(tmp_path: Path) -> None:
    cells = []
    for seed, sims in ((0, (9.0, 6.0)), (1, (9.0, 4.0))):
        run_dir = tmp_path / f"seed{seed}"
        run_dir.mkdir()
        rows = [
            {"step": step, "sim/imagined_return": 10.0, "sim/return": value}
            for step, value in zip((5, 10), sims, strict=True)
        ]
        (run_dir / "metrics.jsonl").write_text("".join(json.dumps(row) + "\n" for row in rows))
        cells.append(cell(0.5, seed, 5.0, 1.0, 5.0, str(run_dir)))
    decision = sweep_decision(cells)
    assert decision["separation"] == {(0.5, None): 10}  # mean simulated 9 then 5 against imagined 10
    table = markdown_table(decision["summary"], decision["separation"])
    header = table.splitlines()[0]
    for title in (
        "imagined return",
        "imagined − λ·u",
        "simulated return",
        "gap (imagined − sim)",
        "mean u/u_ref",
        "imagined length",
        "behaviour @ horizon",
        "sim − behaviour",
        "selection regret",
        "separates at",
    ):
        assert title in header
    assert "κ" not in header  # no cell sets truncate_kappa
    assert table.splitlines()[2].endswith("| 10 |")
    kappa = [{**c, "truncate_kappa": 3.0} for c in cells]
    assert "| κ |" in markdown_table(summarize(kappa), {})
