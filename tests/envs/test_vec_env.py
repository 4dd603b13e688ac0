"""GymVecEnv with real MuJoCo: rsl-rl's VecEnv contract, transitions, time-outs and auto-reset."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from rsl_rl.env import VecEnv

from envs import make_task
from envs.sim.stepping import EpisodeCounter
from envs.sim.vec_env import GymVecEnv


def test_step_follows_the_vec_env_contract() -> None:
    env = GymVecEnv(make_task("ant"), num_envs=3, seed=0)
    assert isinstance(env, VecEnv)
    obs = env.get_observations()
    assert obs["policy"].shape == (3, 105) and obs.batch_size == torch.Size([3])
    before = env.stepper.states.copy()
    obs, rewards, dones, extras = env.step(torch.full((3, 8), 2.0))
    assert rewards.shape == (3,) and dones.shape == (3,) and extras["time_outs"].shape == (3,)
    transition = extras["transition"]
    np.testing.assert_array_equal(transition.states, before)
    np.testing.assert_array_equal(transition.actions, np.ones((3, 8)))  # clipped to the action space
    not_done = ~dones.bool().numpy()
    np.testing.assert_allclose(obs["policy"].numpy()[not_done], transition.next_states[not_done], rtol=1e-6)
    assert env.episode_length_buf.tolist() == [int(d == 0) for d in dones.tolist()]


def test_seeded_envs_are_reproducible_and_differ_across_envs() -> None:
    first = GymVecEnv(make_task("ant"), num_envs=2, seed=5).stepper.states
    again = GymVecEnv(make_task("ant"), num_envs=2, seed=5).stepper.states
    np.testing.assert_array_equal(first, again)
    assert not np.allclose(first[0], first[1])


def test_time_out_reports_the_final_state_and_resets() -> None:
    env = GymVecEnv(make_task("ant"), num_envs=2, seed=0)
    env.episode_length_buf = torch.tensor([env.max_episode_length - 1, 0])  # as init_at_random_ep_len does
    obs, _, dones, extras = env.step(torch.zeros(2, 8))
    transition = extras["transition"]
    assert extras["time_outs"].tolist() == [True, False] and dones.tolist() == [1, 0]
    assert transition.truncated.tolist() == [True, False] and not transition.terminated.any()
    assert not np.allclose(obs["policy"][0].numpy(), transition.next_states[0])  # reset state, not the final one
    assert env.episode_length_buf.tolist() == [0, 1]
    assert extras["log"]["/episode/length"].tolist() == [1.0]


def test_termination_is_not_a_time_out() -> None:
    task = make_task("ant")
    env = GymVecEnv(task, num_envs=1, seed=0)
    flying = env.stepper.states[0].copy()
    flying[task.layout.torso_height] = 1.5  # above the healthy range [0.2, 1.0]; one step cannot bring it back
    env.stepper.set_states(np.array([0]), flying[None])
    _, _, dones, extras = env.step(torch.zeros(1, 8))
    assert extras["transition"].terminated.tolist() == [True] and extras["time_outs"].tolist() == [False]
    assert dones.tolist() == [1]


def test_bad_arguments_are_named() -> None:
    with pytest.raises(ValueError, match="num_envs must be >= 1"):
        GymVecEnv(make_task("ant"), num_envs=0)
    env = GymVecEnv(make_task("ant"), num_envs=2)
    with pytest.raises(ValueError, match=r"actions must have shape \(2, 8\), got \(2, 7\)"):
        env.step(torch.zeros(2, 7))


def test_episode_counter_by_hand() -> None:
    """N = 3, time-out after 2 steps: env 0 terminates at step 2 (not a time-out), env 1 times out at step 2,
    env 2 hits the simulator's own time limit at step 1."""
    counter = EpisodeCounter(3, max_episode_length=2, device=torch.device("cpu"))
    no = np.zeros(3, dtype=bool)
    first = counter.end_step(np.array([1.0, 2.0, 3.0]), no, np.array([False, False, True]))
    assert first.dones.tolist() == [False, False, True] and first.truncated.tolist() == [False, False, True]
    assert first.log["/episode/return"].tolist() == [3.0] and first.log["/episode/length"].tolist() == [1.0]
    second = counter.end_step(np.array([0.5, 0.25, 4.0]), np.array([True, False, False]), no)
    assert second.dones.tolist() == [True, True, False] and second.truncated.tolist() == [False, True, False]
    assert second.log["/episode/return"].tolist() == [1.5, 2.25] and second.log["/episode/length"].tolist() == [2, 2]
    assert counter.episode_length_buf.tolist() == [0, 0, 1]
