"""``mopo compare``: reaching the reference's accuracy, the table and verdict on hand-made cells, and a tiny real
comparison (fixed-32 against adaptive on the linear system) that resumes cell by cell."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import yaml

from mopo.cli import main
from mopo.compare import CompareConfig, first_reaching, reach, run_compare
from mopo.compare_summary import markdown_table, summarize, verdict
from tests.worldmodel.test_trainer import TINY, write_linear_dataset
from worldmodel.config import load_config, parse_overrides
from worldmodel.errors import ConfigError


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
    nan = float("nan")
    cells = [
        _cell("fixed32", 0, "fixed", 0.30, 1000, 1000, 32),
        _cell("fixed32", 1, "fixed", 0.32, 1000, 800, 32),
        _cell("adaptive", 0, "adaptive", 0.29, 400, 300, 10),
        _cell("adaptive", 1, "adaptive", 0.35, 500, nan, 12),
    ]
    summary = summarize(cells)
    reference, adaptive = summary
    assert reference["rmse_short"] == pytest.approx((0.31, 0.01))
    assert adaptive["rmse_short"] == pytest.approx((0.32, 0.03))
    assert adaptive["delta_steps_pct"] == pytest.approx(-55.0)  # 450 / 1000 - 1
    assert adaptive["reached"] == 1 and adaptive["reach_steps"] == pytest.approx((300.0, 0.0))
    table = markdown_table(summary)
    assert (
        "| fixed32 | 2 | 0.310 ± 0.010 | 0.410 ± 0.010 | 1,000 | — | 32.0 | 900 ± 100 (2/2) | 9e+03 ± 1e+03 |" in table
    )
    assert "| adaptive | 2 | 0.320 ± 0.030 | 0.420 ± 0.030 | 450 | -55% | 11.0 | 300 ± 0 (1/2) |" in table
    text = verdict(summary)
    assert "truncation engaged (mean executed rollout length 11.0 of h_max 32" in text
    assert "in 1/2 seeds, with 67% fewer rollout steps (300 against 900)" in text  # 300 / 900 - 1
    assert "Final 32-step RMSE 0.320 ± 0.030 against 0.310 ± 0.010 (+3.2%, equal within one std" in text

    stuck = [_cell("fixed32", 0, "fixed", 0.30, 1000, 1000, 32), _cell("adaptive", 0, "adaptive", 0.4, 1000, nan, 32)]
    text = verdict(summarize(stuck))
    assert "truncation did not engage" in text and "did not reach fixed32's final validation RMSE" in text
    assert "+33.3%, worse (higher))" in text  # one seed: no std to be within

    # Two of 1,000 steps saved (Ant quick: 31.98 of 32) is no engagement: the 1% rule of ENGAGED_FRACTION.
    barely = [
        _cell("fixed32", 0, "fixed", 0.30, 1000, 1000, 32),
        _cell("adaptive", 0, "adaptive", 0.3, 998, 998, 31.98),
    ]
    assert "truncation did not engage (mean executed rollout length 31.98" in verdict(summarize(barely))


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
    assert adaptive["main_rollout_length"] == 4.0 and adaptive["delta_steps_pct"] < 0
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
