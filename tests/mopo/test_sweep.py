"""λ sweeps: every cell trained and evaluated, resumable without redoing finished cells, the behaviour policy's
checkpoint evaluated beside every cell exactly as the cell's policy, tables and plots."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

import mopo.sweep
import mopo.yardstick
from mopo.behaviour import behaviour_at_starts
from mopo.report import sweep_table
from mopo.sweep import SweepConfig, load_sweep_config, run_sweep
from mopo.yardstick import behaviour_checkpoint, cell_yardstick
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


@pytest.fixture(scope="module")
def resumed(wm_run: Path, tmp_path_factory: pytest.TempPathFactory) -> dict:
    """A λ = 0 sweep, then the same folder swept at λ ∈ {0, 2}, counting the trainings and the behaviour
    evaluations: ``folder``, ``result`` (of the second), ``trained`` and ``evaluated`` after each sweep."""
    folder = tmp_path_factory.mktemp("sweep")
    trained: list[float] = []
    evaluated: list[str] = []
    real_train, real_evaluate = mopo.sweep.train_policy, mopo.yardstick.evaluate_policy

    def counting_train(config, progress=None):
        trained.append(config.imagination.penalty_lambda)
        return real_train(config, progress)

    def counting_evaluate(config):
        evaluated.append(Path(config.out).name)
        return real_evaluate(config)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(mopo.sweep, "train_policy", counting_train)
        patch.setattr(mopo.yardstick, "evaluate_policy", counting_evaluate)
        run_sweep(*load_sweep_config(None, sweep_overrides(wm_run, folder, "[0.0]")))
        first = (list(trained), list(evaluated))
        result = run_sweep(*load_sweep_config(None, sweep_overrides(wm_run, folder, "[0.0, 2.0]")))
    return {"folder": folder, "result": result, "first": first, "second": (trained, evaluated)}


def test_sweep_resumes_without_redoing_finished_cells(resumed: dict) -> None:
    folder, result = resumed["folder"], resumed["result"]
    assert resumed["first"] == ([0.0], ["lambda_0_seed_0.json"])
    # the finished λ = 0 cell was read back, not retrained, and its behaviour evaluation too
    assert resumed["second"] == ([0.0, 2.0], ["lambda_0_seed_0.json", "lambda_2_seed_0.json"])

    rows = list(csv.DictReader((folder / "sweep.csv").open()))
    assert [float(row["penalty_lambda"]) for row in rows] == [0.0, 2.0]
    for row in rows:
        gap = float(row["imagined_return"]) - float(row["simulated_return"])
        assert gap == pytest.approx(float(row["gap"]), rel=1e-5, abs=1e-5)
    penalized = {c["penalty_lambda"]: c["imagined_return"] - c["imagined_penalized_return"] for c in result["cells"]}
    for cell in result["cells"]:  # every cell records the u_ref its u was divided by
        assert cell["penalty_mode"] == "normalized" and cell["u_ref"] > 0
        assert cell["u_ref_source"]["source"] == "checkpoint" and cell["u_ref_source"]["split"] == "train"
    assert penalized[0.0] == pytest.approx(0.0, abs=1e-6) and penalized[2.0] >= 0.0
    for row in rows:  # the decision columns: offline selection, behaviour comparison, u / u_ref
        assert int(row["selected_iteration"]) in (2, 3) and float(row["regret"]) >= 0.0  # candidates at K=2 and 3
        improvement = float(row["simulated_return"]) - float(row["behaviour_return"])
        assert improvement == pytest.approx(float(row["improvement"]), rel=1e-6)
        assert float(row["u_ratio"]) > 0.0
    table = (folder / "sweep.md").read_text()
    assert "| 0 | 1 |" in table and "| 2 | 1 |" in table
    assert "sim − behaviour" in table and "selection regret" in table and "**Verdict.** " in table
    assert ("On this data pick λ=" in table) != ("does not predict" in table)  # a pick only where it predicts
    assert "On the starts whose continuation is complete in the data" in table
    assert "checkpoint `" in table and "no checkpoint" not in table
    for name in ("returns_over_lambda", "gap_over_lambda", "uncertainty_over_lambda", "curves_over_iterations"):
        assert (folder / f"{name}.png").stat().st_size > 0


def test_the_behaviour_checkpoint_is_evaluated_as_each_cell_and_the_data_on_its_complete_starts(
    resumed: dict, ant_dataset, tmp_path: Path
) -> None:
    result = resumed["result"]
    checkpoint = Path(ant_dataset.path).parent / "ppo_final.pt"  # the tiny collection's, found beside its dataset
    for cell in result["cells"]:
        name = f"lambda_{cell['penalty_lambda']:g}_seed_0"
        offline = json.loads((Path(cell["run_dir"]) / "final_evaluation.json").read_text())
        behaviour = json.loads((resumed["folder"] / "behaviour" / f"{name}.json").read_text())
        assert behaviour["setup"]["policy_metadata"]["kind"] == "behaviour_policy"
        assert behaviour["setup"]["policy"] == str(checkpoint)
        for key in ("start_rows", "eval", "penalty_lambda", "penalty", "world_model", "dataset"):
            assert behaviour["setup"][key] == offline["setup"][key], key
        yardstick = cell["yardstick"]
        assert yardstick["behaviour_policy"] == str(checkpoint) and yardstick["missing"] is None
        assert yardstick["simulated_return"] == behaviour["simulated"]["return_mean"]
        assert yardstick["imagined_penalized_return"] == behaviour["imagined"]["penalized_return_mean"]
        # the data's continuation, and both policies' MuJoCo returns, over the same complete starts
        rows, history = np.array(offline["setup"]["start_rows"]), offline["setup"]["history"]
        continuation = behaviour_at_starts(ant_dataset, rows, history, offline["setup"]["eval"]["horizon"])
        complete = np.array(continuation["complete"])
        data = yardstick["data"]
        assert data["starts"] == len(rows) == 3 and data["complete_starts"] == int(complete.sum())
        if complete.any():
            for key, report in (("offline_simulated_return", offline), ("behaviour_simulated_return", behaviour)):
                expected = np.mean(np.array(report["per_start"]["simulated_return"])[complete])
                assert data[key] == pytest.approx(expected, rel=1e-6)
            assert data["data_return"] == pytest.approx(continuation["return_at_starts"], rel=1e-6)
    # the imagined and penalized sides are the λ's own: λ = 0 charges nothing, λ = 2 charges u
    by_lambda = {cell["penalty_lambda"]: cell["yardstick"] for cell in result["cells"]}
    assert by_lambda[0.0]["imagined_penalized_return"] == pytest.approx(by_lambda[0.0]["imagined_return"])
    assert by_lambda[2.0]["imagined_penalized_return"] < by_lambda[2.0]["imagined_return"]
    assert by_lambda[0.0]["simulated_return"] == pytest.approx(by_lambda[2.0]["simulated_return"])  # same starts

    # A dataset with no checkpoint beside it (an imported one): the table says so, and the data's row stays.
    imported = tmp_path / "imported" / "dataset"
    imported.mkdir(parents=True)
    path, reason = behaviour_checkpoint("", imported)
    assert path is None and "ppo_final.pt does not exist" in reason and "behaviour_policy=" in reason
    offline = json.loads((Path(result["cells"][0]["run_dir"]) / "final_evaluation.json").read_text())
    bare = [{**c, "yardstick": cell_yardstick(offline, None, reason, ant_dataset)} for c in result["cells"]]
    table = sweep_table(bare)
    assert "no checkpoint" in table and "The behaviour policy was not evaluated (no behaviour checkpoint:" in table
    assert behaviour_checkpoint(str(checkpoint), imported) == (checkpoint, "")  # given, it is used wherever it is
    with pytest.raises(ConfigError, match=r"behaviour_policy .* does not exist"):
        behaviour_checkpoint(str(tmp_path / "missing.pt"), imported)


def test_bad_sweep_input(wm_run: Path, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="lambdas"):
        SweepConfig(lambdas=[-1.0])
    with pytest.raises(ConfigError, match="repeat"):
        SweepConfig(lambdas=[1.0, 1.0])
    with pytest.raises(ConfigError, match="unknown key"):
        load_sweep_config(None, [*sweep_overrides(wm_run, tmp_path, "[0.0]"), "lambdaz=3"])
