"""The end-to-end job at tiny sizes: collect → world model → λ sweep → evaluation → report, then resume."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

import mopo.pipeline
import mopo.sweep
from mopo.cli import main
from tests.mopo.test_train import TINY_WM, tiny_overrides
from worldmodel.config import parse_overrides


@pytest.mark.slow
def test_pipeline_end_to_end_and_resume(tmp_path: Path, monkeypatch) -> None:
    collect = (
        "task: ant\nnum_envs: 4\niterations: 2\nnum_steps_per_env: 64\nmax_segment_length: 48\ntensorboard: false\n"
    )
    (tmp_path / "collect.yaml").write_text(collect)
    (tmp_path / "wm.yaml").write_text(yaml.safe_dump(parse_overrides(TINY_WM)))
    cell = [
        o for o in tiny_overrides(Path("x"), Path("y")) if not o.startswith(("lambda=", "run_dir=", "world_model="))
    ]
    sweep = parse_overrides([*cell, "lambdas=[0.0, 1.0]", "seeds=1", "final_eval_starts=3"])
    (tmp_path / "sweep.yaml").write_text(yaml.safe_dump(sweep))
    out = tmp_path / "out"
    args = [
        "pipeline",
        f"out={out}",
        f"collect={tmp_path / 'collect.yaml'}",
        f"world_model={tmp_path / 'wm.yaml'}",
        f"sweep={tmp_path / 'sweep.yaml'}",
        "long_horizon=16",
    ]
    assert main(args) == 0
    report = (out / "report" / "report.md").read_text()
    assert "## MOPO-PPO λ sweep" in report and "| 0 | 1 |" in report and "| 1 | 1 |" in report
    for name in ("rmse_per_step.png", "returns_over_lambda.png", "curves_over_iterations.png"):
        assert (out / "report" / name).stat().st_size > 0
    for stage in ("collect", "world_model", "sweep", "pipeline"):
        assert (out / "report" / "configs" / f"{stage}.yaml").exists()

    # A rerun skips every finished stage: no collection, no policy training.
    def refuse(*args, **kwargs):
        raise AssertionError("a finished stage ran again")

    monkeypatch.setattr(mopo.pipeline, "collect", refuse)
    monkeypatch.setattr(mopo.sweep, "train_policy", refuse)
    assert main(args) == 0
