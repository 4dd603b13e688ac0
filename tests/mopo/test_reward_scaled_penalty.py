"""The reward-scaled penalty ``lambda * r_scale * u / u_ref``: r_scale is the std of the data's per-step reward on
the training segments, the imagination subtracts exactly that penalty, and every artifact records it."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from mopo.penalty import UncertaintyPenalty, reward_scale
from worldmodel.errors import ConfigError
from worldmodel.reference import ReferenceUncertainty


def test_reward_scale_is_the_std_of_the_training_steps(train_windows) -> None:
    dataset = train_windows.dataset
    steps = [
        dataset.segment(int(i))["rewards"][:-1]  # the last row of a segment has no step
        for i in train_windows.segment_ids
    ]
    expected = float(np.concatenate(steps).astype(np.float64).std())
    assert reward_scale(train_windows) == pytest.approx(expected, rel=1e-12)  # same rows, same float64 sum order
    everything = np.delete(dataset.rewards, dataset.segment_starts + dataset.segment_lengths - 1)
    assert len(train_windows.segment_ids) < dataset.num_segments and everything.size > sum(map(len, steps))


def test_imagination_subtracts_the_reward_scaled_penalty(make_env, train_windows) -> None:
    env = make_env(penalty="reward_scaled", penalty_lambda=2.0)
    scale, reference = reward_scale(train_windows), env.penalty.reference.value
    _, rewards, _, extras = env.step(torch.zeros(env.num_envs, env.num_actions))
    expected = 2.0 * scale * extras["uncertainty_per_env"] / reference
    torch.testing.assert_close(extras["raw_reward"] - rewards, expected)
    described = env.describe()["penalty"]
    assert described["formula"] == "lambda * r_scale * u / u_ref" and described["reward_scale"] == scale
    normalized = make_env(penalty="normalized", penalty_lambda=2.0).describe()["penalty"]
    assert normalized["reward_scale"] is None and normalized["formula"] == "lambda * u / u_ref"


def test_reward_scaled_needs_stored_rewards(train_windows) -> None:
    without = copy.copy(train_windows)
    without.dataset = copy.copy(train_windows.dataset)
    without.dataset.rewards = None  # a format-1 dataset
    with pytest.raises(ConfigError, match=r"needs stored rewards.*penalty=normalized"):
        reward_scale(without)
    with pytest.raises(ConfigError, match="needs the training data"):
        reward_scale(None)
    reference = ReferenceUncertainty(0.25, "checkpoint", "test", "disagreement", 2, "z-units")
    with pytest.raises(ValueError, match="reward_scale > 0"):
        UncertaintyPenalty(1.0, "reward_scaled", reference=reference, reward_scale=0.0)
    assert UncertaintyPenalty(1.0, "reward_scaled", reference=reference, reward_scale=0.5).scale == 0.5 / 0.25
