"""λ sweeps: every cell trained and evaluated, resumable without redoing finished cells, tables and plots."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

import mopo.sweep
from mopo.sweep import SweepConfig, load_sweep_config, run_sweep
from tests.mopo.test_train import TINY_WM, tiny_overrides
from worldmodel.config import load_config
from worldmodel.errors import ConfigError
from worldmodel.train_config import TrainConfig
from worldmodel.trainer import Trainer


@pytest.fixture(scope="module")
def wm_run(ant_dataset, tmp_path_factory: pytest.TempPathFactory) -> Path:
    run_dir = tmp_path_factory.mktemp("sweep_wm")
    Trainer(load_config(TrainConfig, None, [f"data.path={ant_dataset.path}", f"run_dir={run_dir}", *TINY_WM])).fit()
    return run_dir


def sweep_overrides(wm_run: Path, sweep_dir: Path, lambdas: str) -> list[str]:
    cell = [o for o in tiny_overrides(wm_run, sweep_dir / "unused") if not o.startswith(("lambda=", "run_dir="))]
    return [*cell, f"lambdas={lambdas}", "seeds=1", "final_eval_starts=3", f"sweep_dir={sweep_dir}"]


def test_sweep_resumes_without_redoing_finished_cells(wm_run: Path, tmp_path: Path, monkeypatch) -> None:
    calls: list[float] = []
    real_train = mopo.sweep.train_policy

    def counting_train(config, progress=None):
        calls.append(config.imagination.penalty_lambda)
        return real_train(config, progress)

    monkeypatch.setattr(mopo.sweep, "train_policy", counting_train)
    run_sweep(*load_sweep_config(None, sweep_overrides(wm_run, tmp_path, "[0.0]")))
    assert calls == [0.0]
    result = run_sweep(*load_sweep_config(None, sweep_overrides(wm_run, tmp_path, "[0.0, 2.0]")))
    assert calls == [0.0, 2.0]  # the finished λ = 0 cell was read back, not retrained

    rows = list(csv.DictReader((tmp_path / "sweep.csv").open()))
    assert [float(row["penalty_lambda"]) for row in rows] == [0.0, 2.0]
    for row in rows:
        gap = float(row["imagined_return"]) - float(row["simulated_return"])
        assert gap == pytest.approx(float(row["gap"]), rel=1e-5, abs=1e-5)
    penalized = {c["penalty_lambda"]: c["imagined_return"] - c["imagined_penalized_return"] for c in result["cells"]}
    for cell in result["cells"]:  # lambda is dimensionless: every cell records the u_ref it was scaled by
        assert cell["penalty_mode"] == "normalized" and cell["u_ref"] > 0
        assert cell["u_ref_source"]["source"] == "checkpoint" and cell["u_ref_source"]["split"] == "train"
    assert penalized[0.0] == pytest.approx(0.0, abs=1e-6) and penalized[2.0] >= 0.0
    for row in rows:  # the decision columns: offline selection, behaviour comparison, dimensionless u
        assert int(row["selected_iteration"]) in (2, 3) and float(row["regret"]) >= 0.0  # candidates at K=2 and 3
        improvement = float(row["simulated_return"]) - float(row["behaviour_return"])
        assert improvement == pytest.approx(float(row["improvement"]), rel=1e-6)
        assert float(row["u_ratio"]) > 0.0
    table = (tmp_path / "sweep.md").read_text()
    assert "| 0 | 1 |" in table and "| 2 | 1 |" in table
    assert "sim − behaviour" in table and "selection regret" in table and "**Verdict.** " in table
    assert ("On this data pick λ=" in table) != ("does not predict" in table)  # a pick only where it predicts
    for name in ("returns_over_lambda", "gap_over_lambda", "uncertainty_over_lambda", "curves_over_iterations"):
        assert (tmp_path / f"{name}.png").stat().st_size > 0


def test_bad_sweep_input(wm_run: Path, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="lambdas"):
        SweepConfig(lambdas=[-1.0])
    with pytest.raises(ConfigError, match="repeat"):
        SweepConfig(lambdas=[1.0, 1.0])
    with pytest.raises(ConfigError, match="unknown key"):
        load_sweep_config(None, [*sweep_overrides(wm_run, tmp_path, "[0.0]"), "lambdaz=3"])
