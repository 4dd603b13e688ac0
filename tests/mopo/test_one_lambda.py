"""One meaning of λ (issue 20, item 3): u_ref has one definition, stored in the checkpoint when training ends (or
measured at load by the same code), and every evaluation resolves the penalty on the training split as PPO does, so
the simulator evaluator's penalized return is the offline selection's for the same policy and starts."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from mopo.backend_comparison import Rollout
from mopo.dynamics import load_imagination_data
from mopo.imagination_config import ImaginationConfig
from mopo.penalty import resolve_penalty
from mopo.selection import CandidateScorer, confident_return
from mopo.sim_evaluator import SimEvalConfig, SimEvaluator
from tests.mopo.test_train import TINY_WM
from worldmodel.checkpoint import load_checkpoint, load_world_model
from worldmodel.config import load_config
from worldmodel.io import atomic_torch_save
from worldmodel.reference import DEFINITION, ESTIMATORS, measure_reference, reference_uncertainty
from worldmodel.train_config import TrainConfig
from worldmodel.trainer import Trainer


@pytest.fixture(scope="module")
def wm_run(ant_dataset, tmp_path_factory: pytest.TempPathFactory) -> Path:
    run_dir = tmp_path_factory.mktemp("one_lambda_wm")
    Trainer(load_config(TrainConfig, None, [f"data.path={ant_dataset.path}", f"run_dir={run_dir}", *TINY_WM])).fit()
    return run_dir


def test_the_checkpoint_stores_u_ref_and_an_old_one_measures_it_the_same_way(wm_run: Path, tmp_path: Path) -> None:
    world_model = load_world_model(wm_run, "cpu")
    data = load_imagination_data(world_model, "cpu")
    stored = world_model.reference
    assert stored is not None and stored["definition"] == DEFINITION and stored["split"] == "train"
    forecast = data.train.forecast
    assert all(len(stored["values"][estimator]) == forecast for estimator in ESTIMATORS)
    assert stored == measure_reference(world_model.model, data.train)  # the final model on the training windows

    state = load_checkpoint(wm_run / "checkpoint.pt")
    del state["reference_uncertainty"]  # a checkpoint written before u_ref was stored
    atomic_torch_save(tmp_path / "checkpoint.pt", state)
    old = load_world_model(tmp_path, "cpu")
    assert old.reference is None
    for estimator in ESTIMATORS:
        from_checkpoint = reference_uncertainty(world_model, estimator, 2)
        at_load = reference_uncertainty(old, estimator, 2, data.train)
        assert (from_checkpoint.source, at_load.source) == ("checkpoint", "measured_at_load")
        assert from_checkpoint.value == at_load.value == stored["values"][estimator][1]

    world_model.resolved_schedule = {"mode": "adaptive", "threshold": 123.0, "anchor": 2, "threshold_file": "t.yaml"}
    assert reference_uncertainty(world_model, "disagreement", 2).value == stored["values"]["disagreement"][1]


@pytest.mark.parametrize("estimator", ["disagreement", "max_std"])
def test_evaluator_penalized_return_equals_the_selections(wm_run: Path, task, estimator: str) -> None:
    world_model = load_world_model(wm_run, "cpu")
    data = load_imagination_data(world_model, "cpu")
    imagination = ImaginationConfig(
        history=16, num_envs=4, device="cpu", penalty="reward_scaled", penalty_lambda=2.0, uncertainty=estimator
    )

    def policy(observations: torch.Tensor) -> torch.Tensor:
        return 0.3 * torch.tanh(observations[:, : task.action_dim])

    train_starts = SimEvalConfig(num_starts=4, horizon=6, split="train", seed=3)
    scorer = CandidateScorer(train_starts, imagination, world_model, data, task)
    evaluator = SimEvaluator.from_world_model(train_starts, imagination, world_model, data, task)
    assert evaluator.histories.index.tolist() == scorer.evaluator.histories.index.tolist()  # the same starts
    score = scorer.score(policy)
    result = evaluator.evaluate(policy)
    assert result.imagined["penalized_return_mean"] == pytest.approx(score["penalized_return"], rel=1e-6, abs=1e-6)
    assert result.imagined["return_mean"] == pytest.approx(score["return"], rel=1e-6, abs=1e-6)
    evaluator.close()

    held_out = SimEvaluator.from_world_model(
        SimEvalConfig(num_starts=4, horizon=6, split="val", seed=3), imagination, world_model, data, task
    )
    expected = resolve_penalty(imagination, world_model, data.train).describe()  # PPO's penalty
    assert held_out.penalty.describe() == held_out.imagination.env.penalty.describe() == expected
    assert scorer.evaluator.penalty.describe() == expected  # val starts, the training split's penalty
    assert held_out.setup["penalty"]["u_ref_source"]["split"] == "train"
    held_out.close()
    scorer.close()


def test_confident_return_counts_the_starts_whose_mean_u_is_at_most_u_ref() -> None:
    alive = torch.tensor([[True, True, True], [True, True, False]])
    rollout = Rollout(
        states=torch.zeros(3, 3, 1),
        rewards=torch.tensor([[1.0, 2.0, 3.0], [1.0, 2.0, 5.0]]),
        uncertainty=torch.tensor([[0.5, 2.0, 1.0], [1.5, 2.0, 9.0]]),  # mean over taken steps: 1, 2, 1
        alive=alive,
        terminated=torch.tensor([False, False, True]),
    )
    value, fraction = confident_return(rollout, 1.0)
    assert value == pytest.approx((2.0 + 3.0) / 2) and fraction == pytest.approx(2 / 3)
    nothing, none = confident_return(rollout, 0.1)
    assert nothing != nothing and none == 0.0  # NaN: no confident start
