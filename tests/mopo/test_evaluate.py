"""SimEvaluator: the oracle (simulator on both sides) has zero gap; a world model's gap is finite; the bookkeeping."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from mopo.backend_comparison import Rollout, compare
from mopo.behaviour import behaviour_at_starts
from mopo.dynamics import ImaginationData, load_imagination_data
from mopo.episodes import END_CAUSES
from mopo.evaluate import EvaluateConfig, evaluate_policy, load_evaluate_config
from mopo.imagination_config import ImaginationConfig
from mopo.penalty import UncertaintyPenalty
from mopo.policy_file import load_policy
from mopo.sim_evaluator import SimEvalConfig, SimEvaluator
from tests.worldmodel.test_dataset import make_meta, make_segment
from worldmodel.dataset import TrajectoryDataset
from worldmodel.dataset_format import EndReason
from worldmodel.dataset_writer import DatasetWriter
from worldmodel.errors import ConfigError
from worldmodel.normalizer import Normalizer
from worldmodel.reference import ReferenceUncertainty
from worldmodel.uncertainty import UNITS

HISTORY = 16
HORIZON = 24


class LinearPolicy(torch.nn.Module):
    """A fixed deterministic policy: tanh of a random linear map of the observation."""

    def __init__(self, observation_dim: int, action_dim: int) -> None:
        super().__init__()
        generator = torch.Generator().manual_seed(3)
        self.weight = torch.nn.Parameter(0.3 * torch.randn(observation_dim, action_dim, generator=generator))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(obs @ self.weight)


@pytest.fixture(scope="module")
def data(world_model) -> ImaginationData:
    return load_imagination_data(world_model, "cpu")


@pytest.fixture(scope="module")
def policy(task) -> LinearPolicy:
    return LinearPolicy(task.observation_dim, task.action_dim)


def imagination(**changes: object) -> ImaginationConfig:
    fields: dict[str, object] = dict(history=HISTORY, device="cpu", penalty_lambda=2.0)
    fields.update(changes)
    return ImaginationConfig(**fields)  # type: ignore[arg-type]  # test helper; the dataclass validates


def test_oracle_gap_is_zero(world_model, data, task, policy) -> None:
    config = SimEvalConfig(num_starts=5, horizon=HORIZON, seed=1)
    oracle = SimEvaluator.from_world_model(config, imagination(), world_model, data, task, oracle=True)
    result = oracle.evaluate(policy)
    oracle.close()
    simulated = result.simulated["return_mean"]
    assert abs(result.gap["return"]) <= 1e-5 * max(abs(simulated), 1.0)
    assert result.state_rmse["mean"] == pytest.approx(0.0, abs=1e-6)
    assert result.per_start["imagined_length"] == result.per_start["simulated_length"]
    assert result.imagined["uncertainty_mean"] == 0.0
    # the penalty is lambda * u, and u = 0 in the simulator
    assert result.gap["penalized_return"] == pytest.approx(result.gap["return"], abs=1e-6)
    # the task reward tracks gymnasium's own reward (trapezoid forward velocity; envs/ant.py)
    native = result.simulated["native_return_mean"]
    assert abs(native - simulated) <= 0.05 * HORIZON


def test_world_model_gap_is_finite_and_report_is_complete(world_model, data, task, policy) -> None:
    config = SimEvalConfig(num_starts=5, horizon=HORIZON, seed=1)
    evaluator = SimEvaluator.from_world_model(config, imagination(), world_model, data, task)
    result = evaluator.evaluate(policy)
    oracle = SimEvaluator.from_world_model(config, imagination(), world_model, data, task, oracle=True)
    assert torch.equal(evaluator.histories.index, oracle.histories.index)  # the same starts on every evaluator
    for value in (result.gap["return"], result.imagined["return_mean"], result.simulated["return_mean"]):
        assert math.isfinite(value)
    assert result.imagined["uncertainty_mean"] > 0
    penalty = result.imagined["return_mean"] - result.imagined["penalized_return_mean"]
    assert penalty > 0  # lambda = 2 and u > 0 on every taken step
    described = result.setup["penalty"]
    assert described["mode"] == "normalized" and described["u_ref"] == evaluator.imagination.env.penalty.reference.value
    # the penalized return is the imagination's own penalty of the recorded per-step u: lambda * u / u_ref
    imagined = evaluator.rollout(evaluator.imagination, policy)
    expected = ((imagined.rewards - 2.0 * imagined.uncertainty / described["u_ref"]) * imagined.alive).sum(dim=0)
    torch.testing.assert_close(imagined.returns(evaluator.penalty), expected)
    # every terminated env is counted under exactly one cause, on both sides
    for side, rollout in (("imagined", imagined), ("simulated", evaluator.rollout(evaluator.simulator, policy))):
        counts = getattr(result, side)["terminations_by_cause"]
        assert sum(counts.values()) == int(rollout.terminated.sum()), (side, counts)
    report = result.to_dict()
    json.dumps(report, allow_nan=False)  # NaN became null
    assert len(report["state_rmse"]["per_step"]) == HORIZON
    assert set(report["state_rmse"]["groups"]) == set(task.layout.slices)
    assert report["setup"]["penalty_lambda"] == 2.0 and report["setup"]["uncertainty"] == "disagreement"
    assert report["setup"]["num_starts"] == 5 and len(report["per_start"]["start_row"]) == 5
    assert report["behaviour"]["iterations"] == 2 and report["behaviour"]["episode_length_limit"] == 1000
    metrics = result.metrics("sim/")
    assert {"sim/return", "sim/imagined_return", "sim/gap", "sim/state_rmse_mean"} <= set(metrics)
    # the same policy and starts give the same numbers again (reseeded imagination, reset simulators)
    again = evaluator.evaluate(policy)
    assert again.gap == result.gap


def test_compare_masks_steps_after_either_side_terminates(task) -> None:
    """Hand-computed: N = 2 envs, H = 3 steps, D = 105; env 1 terminates at step 2 in imagination."""
    horizon, count, dim = 3, 2, task.state_dim
    normalizer = Normalizer(torch.zeros(dim), torch.full((dim,), 2.0), torch.zeros(8), torch.ones(8))
    sim_states = torch.zeros(horizon + 1, count, dim)
    imagined_states = sim_states.clone()
    imagined_states[1:, 0] = 1.0  # env 0: off by 1 raw = 0.5 z-scored in every dim
    imagined_states[3, 1] = 100.0  # env 1: off only after its termination (masked)
    alive = torch.ones(horizon, count, dtype=torch.bool)
    imagined_alive = alive.clone()
    imagined_alive[2, 1] = False  # env 1 terminated at step 2 (steps 1 and 2 taken)
    rewards = torch.ones(horizon, count)
    imagined = Rollout(imagined_states, 2 * rewards, torch.full((horizon, count), 0.5), imagined_alive, ~alive[0])
    simulated = Rollout(sim_states, rewards, torch.zeros(horizon, count), alive, alive[0] & False)
    raw = UncertaintyPenalty(1.0, "raw")
    result = compare(imagined, simulated, normalizer, task, raw)
    assert result.per_start["imagined_length"] == [3, 2] and result.per_start["simulated_length"] == [3, 3]
    assert result.per_start["imagined_return"] == [6.0, 4.0]
    assert result.per_start["imagined_penalized_return"] == [4.5, 3.0]  # 1 * 0.5 per taken step
    reference = ReferenceUncertainty(0.25, "checkpoint", "hand-set", "disagreement", 2, UNITS["disagreement"])
    normalized = compare(
        imagined, simulated, normalizer, task, UncertaintyPenalty(1.0, "normalized", reference=reference)
    )
    assert normalized.per_start["imagined_penalized_return"] == [0.0, 0.0]  # 1 * 0.5 / 0.25 = 2 per taken step
    assert result.gap["return"] == pytest.approx(((6 - 3) + (4 - 3)) / 2)
    # steps 1, 2: envs 0 (0.5 per dim) and 1 (0) -> sqrt(0.25 / 2); step 3: env 0 only -> 0.5
    assert result.state_rmse["per_step"] == pytest.approx([math.sqrt(0.125), math.sqrt(0.125), 0.5])
    assert result.state_rmse["valid_starts"] == [2, 2, 1]
    assert result.imagined["uncertainty_mean"] == pytest.approx(0.5)
    # no end causes recorded: terminations count under the task's rule
    imagined.terminated = torch.tensor([False, True])  # env 1's termination at step 2
    no_causes = compare(imagined, simulated, normalizer, task, raw)
    assert no_causes.imagined["terminations_by_cause"]["task_terminations"] == 1
    assert sum(no_causes.imagined["terminations_by_cause"].values()) == 1
    assert sum(result.simulated["terminations_by_cause"].values()) == 0
    imagined.end_cause = torch.tensor([-1, END_CAUSES.index("out_of_range_terminations")])
    by_cause = compare(imagined, simulated, normalizer, task, raw).imagined["terminations_by_cause"]
    assert by_cause == {
        "nonfinite_terminations": 0,
        "out_of_range_terminations": 1,
        "task_terminations": 0,
        "learned_terminations": 0,
    }


def test_lambda_alias_and_bad_input(tmp_path) -> None:
    config = load_evaluate_config(None, ["lambda=2", "eval.horizon=8"])
    assert config.imagination.penalty_lambda == 2.0 and config.eval.horizon == 8
    with pytest.raises(ConfigError, match=r"imagination\.penalty_lambda must be a finite number >= 0, got -1"):
        load_evaluate_config(None, ["lambda=-1"])
    with pytest.raises(ConfigError, match="disagree"):
        load_evaluate_config(None, ["lambda=1", "imagination.penalty_lambda=2"])
    with pytest.raises(ConfigError, match="policy is empty"):
        evaluate_policy(EvaluateConfig())
    with pytest.raises(ConfigError, match="does not exist"):
        load_policy(tmp_path / "missing")
    with pytest.raises(ConfigError, match=r"eval\.horizon must be an integer >= 1, got 0"):
        SimEvalConfig(horizon=0)


def test_behaviour_return_from_the_starts(tmp_path: Path) -> None:
    """Hand-computed continuations of the behaviour policy from three starts (history 2, horizon 3)."""
    meta = dataclasses.replace(make_meta(has_termination=True), has_rewards=True, has_end_reasons=True)
    with DatasetWriter(tmp_path / "d", meta) as writer:
        # seed 1: not terminated, cut at the cap after 8 rows; seed 0: terminated after 4 rows.
        cut = make_segment(8, 1, meta)
        writer.append_segment(**cut, rewards=np.arange(8.0), end_reason=EndReason.SEGMENT_CAP)
        writer.append_segment(
            **make_segment(4, 0, meta), rewards=[10.0, 20.0, 30.0, 0.0], end_reason=EndReason.TERMINATED
        )
    dataset = TrajectoryDataset.open(tmp_path / "d")
    # Start rows 0 and 5 of the first segment, row 8 (the second segment's first row): rollouts begin one row later.
    result = behaviour_at_starts(dataset, np.array([0, 5, 8]), history=2, horizon=3)
    # From row 1: rewards 1 + 2 + 3 = 6 (complete). From row 6: one recorded step (reward 6) before the cap cut,
    # incomplete. From row 9: rewards 20 + 30, then the termination: complete.
    assert result["complete_starts"] == 2 and result["starts"] == 3
    assert result["return_at_starts"] == pytest.approx((6.0 + 50.0) / 2)
    assert result["reward_per_step_at_starts"] == pytest.approx((6.0 + 6.0 + 50.0) / (3 + 1 + 2))
    assert result["returns"] == pytest.approx([6.0, 6.0, 50.0]) and result["complete"] == [True, False, True]
