"""World-model evaluation: per-step and long-horizon RMSE, the mean floor, groups, plots, the CLI."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from mopo.cli.main import main
from tests.worldmodel.test_trainer import tiny_config, write_linear_dataset
from worldmodel.base.errors import ConfigError
from worldmodel.data.windows import load_splits
from worldmodel.evaluation.evaluate import EvalConfig, evaluate_run, rollout_errors
from worldmodel.run.checkpoint import load_world_model
from worldmodel.training.trainer import Trainer


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("eval")
    data = write_linear_dataset(root / "data", segments=32, length=160)
    run = root / "run"
    Trainer(tiny_config(data, run, "truncation.iterations=6")).fit()
    return run


def test_errors_per_step_floor_and_groups(trained_run: Path) -> None:
    loaded = load_world_model(trained_run)
    config = EvalConfig(runs=[str(trained_run)], long_horizon=96, max_windows=0)
    result = evaluate_run(loaded, config, torch.device("cpu"))
    short, long = result["short"], result["long"]
    assert len(short["rmse"]) == 32 and len(long["rmse"]) == 96
    assert set(short["group_rmse"]) == {"position", "velocity"}
    # Total RMSE^2 is the dimension-weighted mean of the groups' (2 dims each here).
    groups = np.array([short["group_rmse"]["position"], short["group_rmse"]["velocity"]])
    np.testing.assert_allclose(np.square(short["rmse"]), np.square(groups).mean(axis=0), rtol=1e-5)
    # The floor is the RMS of the z-scored targets, computed here by hand on the same windows.
    _, _, _, val = load_splits(
        tiny_config(Path(loaded.config["data"]["path"]), trained_run).data, "cpu", loaded.normalizer
    )
    targets = val.batch(np.arange(val.num_windows)).states[:, 32:]
    np.testing.assert_allclose(short["mean_floor"], targets.square().mean(dim=(0, 2)).sqrt().numpy(), rtol=1e-5)
    assert all(u >= 0 for u in short["epistemic"])
    # Likewise u: the per-group disagreement, weighted by the groups' sizes (2 dims each), is the overall one.
    group_u = np.array([short["group_epistemic"]["position"], short["group_epistemic"]["velocity"]])
    assert group_u.max() > 0
    np.testing.assert_allclose(short["epistemic"], group_u.mean(axis=0), rtol=1e-5)


def test_rollout_errors_of_a_perfect_copy_are_zero(trained_run: Path) -> None:
    """Evaluating a batch whose targets are the model's own open-loop predictions gives zero error."""
    loaded = load_world_model(trained_run)
    _, _, _, val = load_splits(tiny_config(Path(loaded.config["data"]["path"]), trained_run).data, "cpu")
    batch = val.batch(np.arange(4))
    with torch.no_grad():
        prediction, hidden = loaded.model.encode(batch.states[:, :32], batch.actions[:, :32])
        for row in range(32, 64):
            batch.states[:, row] = loaded.model.feedback_state(prediction)
            prediction, hidden = loaded.model.step(hidden, batch.states[:, row], batch.actions[:, row])
    errors = rollout_errors(loaded.model, [batch], 32, 32, loaded.meta.layout)
    np.testing.assert_allclose(errors.rmse, 0.0, atol=1e-5)


def test_eval_wm_cli_writes_report_and_plots(trained_run: Path, tmp_path: Path) -> None:
    out = tmp_path / "eval"
    code = main(["eval-wm", f"runs=[{trained_run}]", f"out={out}", "long_horizon=96", "device=cpu"])
    assert code == 0
    for name in (
        "eval.json",
        "rmse_per_step.png",
        "rmse_long_horizon.png",
        "rmse_per_group.png",
        "training_curves.png",
    ):
        assert (out / name).stat().st_size > 0, name


def test_bad_eval_input() -> None:
    with pytest.raises(ConfigError, match="runs is empty"):
        EvalConfig()
    with pytest.raises(ConfigError, match="does not exist"):
        load_world_model("no/such/run")
