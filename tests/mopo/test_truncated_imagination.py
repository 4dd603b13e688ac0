"""Uncertainty-truncated imagination: an episode ends as a time-out (not a termination) at the first step whose u
exceeds kappa * u_ref, and the ended episodes are counted by cause."""

from __future__ import annotations

import math

import torch

from mopo.imagination.episodes import END_CAUSES
from tests.mopo.test_one_u import small_step_model

UNCERTAIN = END_CAUSES.index("uncertainty_time_outs")


def make(make_env, world_model, **changes):
    """8 envs of a per-head model with small residuals (no task terminations in a few steps), no range guard."""
    model = small_step_model(world_model, feedback="per_head")
    return make_env(model=model, range_margin=math.inf, **changes)


def test_tiny_kappa_ends_every_episode_at_its_first_step_as_a_time_out(make_env, world_model) -> None:
    env = make(make_env, world_model, truncate_kappa=1e-12)
    _, _, dones, extras = env.step(torch.zeros(8, 8))
    assert (extras["uncertainty_per_env"] > env.penalty.truncation_threshold).all()
    assert dones.all() and extras["time_outs"].all() and not extras["terminated"].any()
    assert (extras["end_cause"] == UNCERTAIN).all()
    assert extras["log"]["/imagination/uncertainty_time_outs"].item() == 8.0
    assert extras["log"]["/imagination/episode_length"].tolist() == [1.0] * 8
    summary = env.episode_summary()
    assert summary["uncertainty_time_outs"] == 8 and summary["episodes"] == 8 and summary["episode_length_mean"] == 1
    assert env.describe()["penalty"]["truncate_kappa"] == 1e-12


def test_huge_kappa_never_truncates(make_env, world_model) -> None:
    env = make(make_env, world_model, truncate_kappa=1e12, episode_length=3)
    for step in range(1, 4):
        _, _, dones, extras = env.step(torch.zeros(8, 8))
        assert bool(dones.all()) == (step == 3) and not extras["terminated"].any()
    counts = env.termination_counts()
    assert counts["uncertainty_time_outs"] == 0 and counts["horizon_time_outs"] == 8
    assert env.episode_summary()["episode_length_mean"] == 3.0


def test_kappa_between_truncates_exactly_the_envs_above_it(make_env, world_model) -> None:
    """Same seed, same starts: the envs whose first-step u exceeds kappa * u_ref time out, the others go on."""
    probe = make(make_env, world_model)
    _, _, _, extras = probe.step(torch.zeros(8, 8))
    u = extras["uncertainty_per_env"]
    threshold = float(u.median())
    env = make(make_env, world_model, truncate_kappa=threshold / probe.penalty.reference.value)
    _, rewards, dones, extras = env.step(torch.zeros(8, 8))
    torch.testing.assert_close(extras["uncertainty_per_env"], u)  # same starts, same heads
    above = u > env.penalty.truncation_threshold
    assert 0 < int(above.sum()) < 8
    assert torch.equal(extras["time_outs"], above) and torch.equal(dones.bool(), above)
    assert not extras["terminated"].any()
    assert torch.equal(extras["end_cause"], torch.where(above, UNCERTAIN, -1))
    # the truncated step is still rewarded and penalized (PPO bootstraps after it)
    torch.testing.assert_close(extras["raw_reward"] - rewards, extras["penalty"])
    assert (extras["penalty"] > 0).all()


def test_terminations_take_precedence_and_counts_add_up(make_env, identity_world_model, task) -> None:
    """An env that is out of range at the step it would time out counts once, as the range guard's."""
    env = make_env(model=identity_world_model, episode_length=1, range_margin=0.5)
    histories = env.sample_histories(1)
    histories.states[0, -1, task.layout.joint_pos.start] += 1e4
    env.reset(torch.tensor([2]), histories)
    _, _, dones, extras = env.step(torch.zeros(8, 8))
    # the rejected step ends as a time-out too (rejected_end=time_out), but counts once, as the guard's
    assert dones.all() and extras["time_outs"].all() and not extras["terminated"].any()
    assert extras["rejected"].tolist() == [i == 2 for i in range(8)]
    counts = env.termination_counts()
    assert counts["out_of_range_terminations"] == 1 and counts["horizon_time_outs"] == 7
    assert sum(counts.values()) == 8
