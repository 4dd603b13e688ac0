"""``mopo compare``: reaching the reference's accuracy, the table and verdict on hand-made cells, and a tiny real
comparison (fixed-32 against adaptive on the linear system) that resumes cell by cell."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import yaml

from mopo.cli.main import main
from mopo.experiments.compare import CompareConfig, first_reaching, reach, run_compare
from mopo.reports.compare_summary import markdown_table, summarize, verdict
from tests.worldmodel.test_trainer import TINY, write_linear_dataset
from worldmodel.base.config import load_config, parse_overrides
from worldmodel.base.errors import ConfigError


def _row(step: int, val: float | None, steps: float, flops: float, wall: float) -> dict:
    row = {
        "step": step,
        "world_model/cumulative_rollout_steps": steps,
        "world_model/cumulative_flops": flops,
        "world_model/wall_time_s": wall,
    }
    if val is not None:
        row["world_model/val_rmse_mean"] = val
    return row


def test_reaching_is_the_first_validated_row_at_or_below_the_target() -> None:
    rows = [_row(1, 0.5, 1, 10, 1), _row(2, None, 9, 90, 2), _row(3, 0.3, 12, 120, 3), _row(4, 0.2, 20, 200, 4)]
    assert first_reaching(rows, 0.3)["step"] == 3  # equal counts as reached; the unvalidated row 2 never does
    assert reach(rows, 0.25) == {"reach_steps": 20, "reach_flops": 200, "reach_wall_s": 4}
    never = reach(rows, 0.1)
    assert first_reaching(rows, 0.1) is None and all(math.isnan(value) for value in never.values())


nan = float("nan")


def _cell(variant: str, seed: int, mode: str, rmse: float, steps: float, reach_steps: float, main: float) -> dict:
    return {
        "variant": variant,
        "seed": seed,
        "mode": mode,
        "h_max": 32,
        "horizon": 32,
        "long_horizon": 160,
        "threshold": 0.1 if mode == "adaptive" else None,
        "anchor": 2,
        "rmse_short": rmse,
        "rmse_long": rmse + 0.1,
        "final_val_rmse": rmse,
        "rollout_steps": steps,
        "flops": 10 * steps * 1e12,
        "wall_s": steps / 10,
        "main_rollout_length": main,
        "reach_steps": reach_steps,
        "reach_flops": 10 * reach_steps * 1e12,
        "reach_wall_s": reach_steps / 10,
    }


def test_table_and_verdict_on_hand_made_cells() -> None:
    cells = [
        *(_cell("fixed32", seed, "fixed", rmse, 1000, 900, 32) for seed, rmse in ((0, 0.30), (1, 0.32), (2, 0.31))),
        _cell("adaptive", 0, "adaptive", 0.29, 400, 300, 10),
        _cell("adaptive", 1, "adaptive", 0.35, 500, 360, 12),
        _cell("adaptive", 2, "adaptive", 0.31, 450, 330, 11),
    ]
    summary = summarize(cells)
    reference, adaptive = summary
    assert reference["rmse_short"] == pytest.approx((0.31, math.sqrt(2 / 3) * 0.01))
    assert adaptive["reached"] == 3 and adaptive["reach_steps"] == pytest.approx((330.0, math.sqrt(600)))
    steps = adaptive["paired"]["rollout_steps"]  # per seed 400/1000, 500/1000, 450/1000 - 1: -55% ± 4.303 * 5%
    assert steps["seeds"] == 3 and steps["mean"] == pytest.approx(-0.55)
    assert steps["high"] - steps["mean"] == pytest.approx(4.3027 * 0.05 / math.sqrt(3), abs=1e-4)
    table = markdown_table(summary)
    assert "| fixed32 | 3 | 0.310 ± 0.008 | 0.410 ± 0.008 | 1,000 | 32.0 | 900 ± 0 (3/3) | 9e+03 ± 0 |" in table
    # Per seed: steps -60 / -50 / -55%; saved 1 - 10/32, 12/32, 11/32 (std 3.1%); to reach 300, 360, 330 of 900.
    assert (
        "| adaptive | 3 | +2.0% [-14.4%, +18.4%] | +1.5% [-10.9%, +14.0%] | -55% [-67%, -43%] | 66% [58%, 73%] |"
        in table
    )
    assert "| -63% [-72%, -55%] (3/3) |" in table
    text = verdict(summary)
    assert "adaptive: truncation engaged, saving 65.6% [57.9%, 73.4%] of the main phase's rollout steps" in text
    assert (
        "Cumulative rollout steps 450 against fixed32's 1,000: -55% [-67%, -43%] over 3 paired seeds, better." in text
    )
    assert (
        "in 3/3 seeds. To reach it, over the 3 seeds where both did: rollout steps -63% [-72%, -55%] (better)" in text
    )
    assert (
        "Final 32-step RMSE 0.317 ± 0.025 against 0.310 ± 0.008: +2.0% [-14.4%, +18.4%] over 3 paired seeds, " in text
    )
    assert "no measurable difference." in text

    one = [_cell("fixed32", 0, "fixed", 0.30, 1000, 1000, 32), _cell("adaptive", 0, "adaptive", 0.4, 1000, nan, 32)]
    text = verdict(summarize(one))
    assert "truncation did not engage (every main-phase rollout ran to h_max 32" in text
    assert "did not reach fixed32's final validation RMSE (seed by seed; 0.300 on average) in its one seed" in text
    assert "+33.3% over 1 paired seed, one seed: no comparison." in text  # no spread: no better or worse


def test_reach_saving_pairs_the_seeds_that_reached() -> None:
    # The reference reaches in 1,000 / 1,600 / 1,000 steps; the variant in 900 / never / 900. Over all of the
    # reference's seeds against the variant's reaching ones, 900 / 1,200 - 1 = -25%; paired, -10% in each seed.
    cells = [
        *(_cell("fixed32", seed, "fixed", 0.3, 2000, reach, 32) for seed, reach in enumerate((1000, 1600, 1000))),
        *(_cell("fixed8", seed, "fixed", 0.3, 500, reach, 8) for seed, reach in enumerate((900, nan, 900))),
    ]
    row = summarize(cells)[1]
    assert row["reached"] == 2 and row["paired"]["reach_steps"]["seeds"] == 2
    assert row["paired"]["reach_steps"]["mean"] == pytest.approx(-0.1)
    assert "| -10% [-10%, -10%] (2/3) |" in markdown_table(summarize(cells))
    text = verdict(summarize(cells))
    assert "in 2/3 seeds. To reach it, over the 2 seeds where both did: rollout steps -10% [-10%, -10%], FLOPs" in text
    assert "No saving is claimed: 1 of its 3 seeds did not reach it." in text
    assert "25%" not in text and "(better)" not in text


def test_truncation_is_engaged_only_when_its_interval_excludes_none() -> None:
    # A few steps saved in one seed of three (anchor@8 on ANYmal quick: 31.96 of 32) is not measurably more than none.
    cells = [_cell("fixed32", seed, "fixed", 0.3, 1000, 1000, 32) for seed in range(3)]
    barely = [
        _cell("adaptive", seed, "adaptive", 0.3, 1000, 1000, length) for seed, length in enumerate((31.88, 32, 32))
    ]
    text = verdict(summarize(cells + barely))
    assert "adaptive: truncation saved 0.1% [-0.4%, 0.7%] of the main phase's rollout steps, not measurably" in text
    steady = [
        _cell("adaptive", seed, "adaptive", 0.3, 990, 990, length) for seed, length in enumerate((31.8, 31.7, 31.8))
    ]
    assert "adaptive: truncation engaged, saving 0.7% [0.3%, 1.2%]" in verdict(summarize(cells + steady))


@pytest.fixture(scope="module")
def variants(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """Tiny fixed-32 and adaptive configs (threshold 1e-6: every main-phase rollout stops at h_min = 4)."""
    folder = tmp_path_factory.mktemp("compare_configs")
    data = write_linear_dataset(folder / "linear")
    common = [f"data.path={data}", *TINY]
    fixed = folder / "fixed32.yaml"
    fixed.write_text(yaml.safe_dump(parse_overrides([*common, "truncation.fixed_horizon=32"])))
    adaptive = folder / "adaptive.yaml"
    adaptive.write_text(
        yaml.safe_dump(parse_overrides([*common, "truncation.mode=adaptive", "truncation.threshold=1e-6"]))
    )
    return fixed, adaptive


def _mtimes(out: Path) -> dict[str, int]:
    return {str(path): path.stat().st_mtime_ns for path in out.glob("*/*") if path.name != "cell.json"}


def test_compare_writes_the_table_figures_and_resumes_cell_by_cell(variants, tmp_path: Path, capsys) -> None:
    out = tmp_path / "compare"
    args = ["compare", f"variants=[{variants[0]},{variants[1]}]", "seeds=2", f"out={out}", "long_horizon=64"]
    assert main(args) == 0
    assert "truncation engaged" in capsys.readouterr().out
    result = json.loads((out / "compare.json").read_text())
    assert [(c["variant"], c["seed"]) for c in result["cells"]] == [
        ("fixed32", 0),
        ("fixed32", 1),
        ("adaptive", 0),
        ("adaptive", 1),
    ]
    adaptive = result["summary"][1]
    assert adaptive["main_rollout_length"] == 4.0 and adaptive["paired"]["rollout_steps"]["high"] < 0
    assert (out / "fixed32_seed0" / "checkpoint.pt").is_file() and (out / "adaptive_seed1" / "cell.json").is_file()
    assert "| adaptive | 2 |" in (out / "compare.md").read_text()
    assert len((out / "compare.csv").read_text().splitlines()) == 5
    for name in ("rmse_vs_compute", "step_rmse_equal_compute", "schedule", "warmup_uncertainty"):
        assert (out / f"compare_{name}.png").stat().st_size > 10_000

    # Rerun: every cell is read back, nothing is trained or rewritten, even with a config change that a
    # resuming Trainer would refuse (the change is recorded instead).
    before = _mtimes(out)
    (out / "fixed32_seed1" / "cell.json").unlink()  # a run of the old script: a final checkpoint, no cell.json
    config = load_config(CompareConfig, None, [*args[1:], "overrides=[optim.lr=0.002]"])
    again = run_compare(config)
    assert [c["status"] for c in again["cells"]] == ["read", "evaluated", "read", "read"]
    assert all(c["config_changes"] == ["optim.lr"] for c in again["cells"])
    assert _mtimes(out) == before
    assert again["summary"][1]["rmse_short"] == pytest.approx(adaptive["rmse_short"])

    # More iterations: each cell resumes from its checkpoint through the Trainer.
    longer = run_compare(
        load_config(CompareConfig, None, [*args[1:], "seeds=1", "overrides=[truncation.iterations=9]"])
    )
    assert [(c["status"], c["iteration"]) for c in longer["cells"]] == [("trained", 9), ("trained", 9)]


def test_bad_config_is_named(variants, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="variants is empty"):
        CompareConfig()
    with pytest.raises(ConfigError, match="does not exist"):
        CompareConfig(variants=[str(tmp_path / "missing.yaml")])
    with pytest.raises(ConfigError, match="share a file name"):
        CompareConfig(variants=[str(variants[0]), str(variants[0])])
