"""The sweep's decision aid on hand-made numbers: separation rule, paired λ picks, the gap trend's permutation test,
verdict, table columns."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from mopo.lambda_rule import pick_offline, pick_simulated
from mopo.report import sweep_decision, sweep_table
from mopo.sweep_summary import (
    behaviour_note,
    continuation_note,
    continuation_table,
    markdown_table,
    separation_iteration,
    summarize,
)


def yardstick(behaviour: float | None = 10.0, complete: int = 4, starts: int = 32) -> dict:
    """A cell's yardstick (mopo.yardstick.cell_yardstick): the checkpoint's returns (None: no checkpoint) and the
    data's continuation on ``complete`` of ``starts`` starts."""
    evaluated = behaviour is not None
    data = {"starts": starts, "complete_starts": complete, "data_return": -4.0 if complete else None}
    data["offline_simulated_return"] = 1.0 if complete else None
    data["behaviour_simulated_return"] = 2.0 if complete and evaluated else None
    return {
        "behaviour_policy": "/runs/collect/ppo_final.pt" if evaluated else None,
        "missing": None if evaluated else "no behaviour checkpoint: /data/ppo_final.pt does not exist",
        "iteration": 65 if evaluated else None,
        "imagined_return": behaviour + 1.0 if evaluated else None,
        "imagined_penalized_return": behaviour if evaluated else None,
        "simulated_return": behaviour,
        "starts": starts,
        "horizon": 160,
        "data": data,
    }


def cell(
    penalty_lambda: float,
    seed: int,
    gap: float,
    offline: float,
    simulated: float,
    run_dir: str = "",
    confident: float | None = None,
) -> dict:
    """A cell whose λ criterion (the confident return) is ``confident``, else ``offline``."""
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
        "yardstick": yardstick(),
        "selection": {
            "selected_iteration": 4,
            "selected_offline_return": offline,
            "selected_confident_return": offline if confident is None else confident,
            "regret": 1.0,
        },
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
        *(cell(0.0, seed, 9.0, offline, 3.0) for seed, offline in enumerate((5.0, 7.0, 6.0))),  # the best: 6 ± 0.8
        # λ=1: 5.5, 6.5, 5.0, per seed +0.5, -0.5, -1.0 from the best: interval [-2.2, +1.6], so the pick
        *(cell(1.0, seed, 4.0, offline, 6.0 + seed) for seed, offline in enumerate((5.5, 6.5, 5.0))),
        # λ=2: -3 from the best in every seed, measurably below; the simulator's best
        *(cell(2.0, seed, 1.0, offline, 9.0) for seed, offline in enumerate((2.0, 4.0, 3.0))),
    ]
    summary = summarize(cells)
    assert summary[0]["offline_return"] == pytest.approx((6.0, math.sqrt(2 / 3)))
    assert summary[1]["per_seed"]["offline_return"] == {0: 5.5, 1: 6.5, 2: 5.0}
    assert pick_offline(summary)["penalty_lambda"] == 1.0
    assert pick_simulated(summary)["penalty_lambda"] == 2.0
    assert summary[0]["u_ratio"][0] == pytest.approx(0.5) and summary[0]["improvement"][0] == pytest.approx(-7.0)
    # Two seeds cannot tell λ=2 from the best (t = 12.7): the safer, larger λ is taken.
    assert pick_offline(summarize([c for c in cells if c["seed"] < 2]))["penalty_lambda"] == 2.0
    # One seed allows no comparison: the best alone.
    assert pick_offline(summarize([c for c in cells if c["seed"] == 0]))["penalty_lambda"] == 1.0


LAMBDAS = (0.0, 0.5, 1.0, 2.0, 5.0)


def test_verdict_shrinking_gap_and_a_policy_that_beats_the_behaviour() -> None:
    # |gap| falls with λ in every seed, by more than the seeds differ: 5 λ x 3 seeds, (5!)^3 arrangements, so drawn.
    cells = [cell(lam, seed, 9.0 - lam + 0.2 * seed, 5.0 - lam, 12.0 + seed) for lam in LAMBDAS for seed in range(3)]
    text = sweep_decision(cells)["verdict"]
    assert "|gap| shrinks with λ (Spearman ρ = -0.9" in text
    assert "over 15 cells of 5 λ values, permutation p = 0.0001, λ permuted within each seed, 9,999 seeded" in text
    assert "over 3 seeds at each λ: λ=0: 9.2 [8.7, 9.7], λ=0.5" in text  # 9, 9.2, 9.4: ± 4.303 * 0.2 / sqrt(3)
    assert "Imagination overestimates measurably at every λ (gap > 0)." in text
    # simulated - behaviour = 2, 3, 4 per seed: 3 ± 4.303 / sqrt(3)
    assert "measurably beats the behaviour policy's checkpoint, evaluated as the offline policy from the same" in text
    assert "λ=0 (+3 [+0.516, +5.48]" in text
    # the criterion 5 - λ against simulated returns that differ by seed only: no rank agreement, no recommendation
    assert "does not predict the simulated return on this sweep (Spearman ρ = +0.00 with the simulated return" in text
    assert "so no λ is recommended offline" in text and "On this data pick" not in text
    assert sweep_decision(cells)["offline_pick"] is None


def test_verdict_judges_the_size_of_a_negative_gap() -> None:
    cells = [cell(lam, seed, -3.0 / (1.0 + lam) - 0.1 * seed, 1.0, 4.0) for lam in LAMBDAS for seed in range(3)]
    text = sweep_decision(cells)["verdict"]
    assert "|gap| shrinks with λ (Spearman ρ = -0.9" in text  # -3 -> -0.5 is closer to the simulator
    assert "Imagination underestimates measurably at every λ (gap < 0)." in text


def test_verdict_needs_a_measurable_trend_and_difference() -> None:
    # A perfect order over 3 λ values of one seed is one of 3! = 6 orders: p = 2/6, no trend.
    few = [cell(lam, 0, gap, 1.0, 4.0) for lam, gap in ((0.0, 1.0), (1.0, 2.0), (5.0, 3.0))]
    text = sweep_decision(few)["verdict"]
    assert "|gap| shows no trend over λ (Spearman ρ = +1.00 over 3 cells of 3 λ values, permutation p = 0.33" in text
    assert "exact over all 6 arrangements" in text
    assert "No λ's offline policy measurably beats the behaviour policy's checkpoint" in text
    assert "over 1 seed, one seed: no comparison." in text
    assert "does not predict" in text  # equal criteria rank nothing
    # Over 5 λ values a perfect order is 2 of 120 orders: it grows.
    five = [cell(lam, 0, 1.0 + lam, 1.0, 4.0) for lam in LAMBDAS]
    assert (
        "|gap| grows with λ (Spearman ρ = +1.00 over 5 cells of 5 λ values, permutation p = 0.017,"
        in (sweep_decision(five)["verdict"])
    )
    # A flat sweep: seed noise and no order in λ.
    noise = (3.0, 1.0, 2.0, 1.5, 2.5, 1.0, 2.9, 1.1, 2.0, 1.2, 3.1, 1.9, 2.0, 1.0, 2.6)
    flat = [cell(lam, seed, noise[3 * i + seed], 1.0, 4.0) for i, lam in enumerate(LAMBDAS) for seed in range(3)]
    assert "|gap| shows no trend over λ" in sweep_decision(flat)["verdict"]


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
        "behaviour: simulated",
        "behaviour: imagined",
        "sim − behaviour",
        "selection regret",
        "separates at",
    ):
        assert title in header
    assert "κ" not in header  # no cell sets truncate_kappa
    assert table.splitlines()[2].endswith("| 10 |")
    kappa = [{**c, "truncate_kappa": 3.0} for c in cells]
    assert "| κ |" in markdown_table(summarize(kappa), {})


def test_the_lambda_criterion_recommends_only_where_it_predicts() -> None:
    # The criterion rises with the simulated return in every seed (λ permuted within seeds: (5!)^3, drawn).
    cells = [
        cell(lam, seed, 1.0, -lam, 4.0 + lam + 0.1 * seed, confident=10.0 + 0.9 * lam + seed)
        for lam in LAMBDAS
        for seed in range(3)
    ]
    decision = sweep_decision(cells)
    prediction = decision["criterion_prediction"]
    assert prediction["predicts"] and prediction["rho"] > 0.5 and prediction["cells"] == 15
    assert prediction["p_value"] < 0.05 and not prediction["exact"]
    text = decision["verdict"]
    assert "On this data pick λ=5 (offline rule: the largest λ whose confident return" in text
    assert "the criterion predicts when ρ ≥ 0.5 and p < 0.05" in text
    assert "The simulator would have chosen the same." in text
    assert decision["offline_pick"] == (5.0, None)
    # the penalized return falls with λ by construction; the rule does not rank by it
    summary = decision["summary"]
    assert pick_offline(summary, "offline_return")["penalty_lambda"] == 0.0
    assert pick_offline(summary)["penalty_lambda"] == 5.0
    # The same criterion against simulated returns in the opposite order: it does not predict.
    reversed_cells = [
        cell(lam, seed, 1.0, -lam, 4.0 - lam, confident=10.0 + lam + 0.1 * seed) for lam in LAMBDAS for seed in range(3)
    ]
    reversed_decision = sweep_decision(reversed_cells)
    assert not reversed_decision["criterion_prediction"]["predicts"] and reversed_decision["offline_pick"] is None
    assert "does not predict the simulated return on this sweep (Spearman ρ = -0." in reversed_decision["verdict"]


def test_the_notes_name_the_checkpoint_and_the_starts_the_continuation_covers() -> None:
    cells = [cell(0.0, 0, 1.0, 1.0, 3.0), {**cell(0.0, 1, 1.0, 1.0, 3.0), "yardstick": yardstick(complete=2)}]
    note = behaviour_note(cells)
    assert "checkpoint `/runs/collect/ppo_final.pt` (rsl-rl iteration 65)" in note
    assert "the same 32 held-out starts per seed, 160 steps" in note and "(2 of 2 cells)" in note
    summary = summarize(cells)
    table = continuation_table(summary, continuation_note(cells))
    # the count sums the seeds' complete starts; each policy's column is its mean over exactly those starts
    assert "| 0 | 2 | 6 of 64 | -4 ± 0 | 2 ± 0 | 1 ± 0 | 5 ± 0 |" in table
    assert "over the 160 steps after each start, on the starts whose continuation is complete" in table
    rewardless = [{**cells[0], "yardstick": {**yardstick(), "data": {"starts": 32, "complete_starts": 0}}}]
    rewardless[0]["yardstick"]["data"]["missing"] = "stores no rewards (dataset format 1)"
    assert continuation_note(rewardless) == "The data's continuation: none (stores no rewards (dataset format 1))."


def test_without_a_checkpoint_the_table_and_verdict_say_so() -> None:
    cells = [{**cell(lam, seed, 1.0, 1.0, 3.0), "yardstick": yardstick(None)} for lam in (0.0, 1.0) for seed in (0, 1)]
    text = sweep_table(cells)
    main = text.splitlines()[2]
    assert main.count("no checkpoint") == 3  # behaviour simulated, imagined, and sim − behaviour
    reason = "(no behaviour checkpoint: /data/ppo_final.pt does not exist)"
    assert f"Behaviour: no checkpoint, not evaluated {reason}" in text
    assert f"The behaviour policy was not evaluated {reason}, so no λ's offline policy is compared" in text
    # the data's continuation stays, with the offline policy on the same starts and no behaviour column value
    assert "| 0 | 2 | 8 of 64 | -4 ± 0 | no checkpoint | 1 ± 0 | 5 ± 0 |" in text
