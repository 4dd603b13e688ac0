"""The shared autoregressive rollout: truncation really stops the computation where the schedule says."""

from __future__ import annotations

import pytest
import torch

from worldmodel.model.network import ModelConfig, WorldModel
from worldmodel.truncation.rollout import autoregressive_rollout
from worldmodel.truncation.schedules import Adaptive, Fixed


class CountingModel(WorldModel):
    """The real model, counting its autoregressive steps."""

    steps = 0

    def step(self, hidden, state, action):
        self.steps += 1
        return super().step(hidden, state, action)


@pytest.fixture
def model_and_batch() -> tuple[CountingModel, torch.Tensor, torch.Tensor]:
    torch.manual_seed(0)
    model = CountingModel(ModelConfig(hidden_size=16, num_layers=1, num_heads=3, head_hidden=[16]), 4, 2)
    return model, torch.randn(8, 64, 4), torch.randn(8, 64, 2)


def test_adaptive_stops_computing_at_the_first_step_from_h_min_reaching_t(model_and_batch) -> None:
    model, states, actions = model_and_batch
    with torch.no_grad():
        full = autoregressive_rollout(model, states, actions, 32, 32, record_uncertainty=True)
    u = full.batch_uncertainty
    assert full.executed_steps == 32 and model.steps == 31
    # Choose T so that the first step i >= 4 with u_i >= T is a known k (u_k is the largest of steps 4..k).
    for k in (4, 9, 20):
        threshold = max(u[3:k])
        expected = next(i for i in range(4, 33) if u[i - 1] >= threshold)
        model.steps = 0
        schedule = Adaptive(threshold, h_min=4, h_max=32)
        seen: list[int] = []
        with torch.no_grad():
            stats = autoregressive_rollout(
                model,
                states,
                actions,
                32,
                schedule.max_steps,
                schedule=schedule,
                on_step=lambda step, prediction, row, seen=seen: seen.append(step),
                record_uncertainty=True,
            )
        assert stats.executed_steps == expected <= k
        assert seen == list(range(1, expected + 1))
        assert model.steps == expected - 1  # no model step is computed past the stop
        assert stats.batch_uncertainty == pytest.approx(u[:expected], rel=1e-5)


def test_threshold_zero_stops_at_h_min_and_infinite_runs_to_h_max(model_and_batch) -> None:
    model, states, actions = model_and_batch
    for threshold, expected in ((0.0, 4), (1e9, 32)):
        schedule = Adaptive(threshold, h_min=4, h_max=32)
        with torch.no_grad():
            stats = autoregressive_rollout(model, states, actions, 32, 32, schedule=schedule, record_uncertainty=True)
        assert stats.executed_steps == expected


def test_fixed_horizon_and_short_windows(model_and_batch) -> None:
    model, states, actions = model_and_batch
    model.steps = 0
    stats = autoregressive_rollout(model, states, actions, 32, 8, schedule=Fixed(8))
    assert stats.executed_steps == 8 and model.steps == 7 and stats.batch_uncertainty == []
    with pytest.raises(ValueError, match="too short"):
        autoregressive_rollout(model, states[:, :40], actions[:, :40], 32, 16)
