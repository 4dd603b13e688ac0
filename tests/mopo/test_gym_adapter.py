"""The gymnasium views of the imagination pass gymnasium's own checks and its vector wrappers."""

from __future__ import annotations

import math
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.utils.passive_env_checker import check_action_space, check_observation_space
from gymnasium.vector import AutoresetMode

from mopo.gym_adapter import ImaginationSingleEnv, ImaginationVectorEnv


def identity_vector_env(make_env, model, mode: AutoresetMode = AutoresetMode.NEXT_STEP) -> ImaginationVectorEnv:
    """4 envs of the identity model (no terminations), horizon 3."""
    return ImaginationVectorEnv(make_env(model=model, num_envs=4, horizon=3, range_margin=math.inf), mode)


def test_vector_env_api_same_step(make_env, identity_world_model) -> None:
    env = identity_vector_env(make_env, identity_world_model, AutoresetMode.SAME_STEP)
    assert isinstance(env, gymnasium.vector.VectorEnv) and env.num_envs == 4
    assert env.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    assert env.metadata["imagination"]["uncertainty"] == "disagreement"
    check_observation_space(env.single_observation_space)
    check_action_space(env.single_action_space)
    assert env.single_action_space.shape == (8,) and (env.single_action_space.high == 1).all()
    assert env.observation_space.shape == (4, 105) and env.action_space.shape == (4, 8)
    obs, info = env.reset(seed=5)
    assert obs in env.observation_space and info == {} and obs.dtype == np.float32
    again, _ = env.reset(seed=5)
    np.testing.assert_array_equal(obs, again)
    env.action_space.seed(0)
    for _ in range(3):
        obs, rewards, terminations, truncations, infos = env.step(env.action_space.sample())
        assert obs in env.observation_space and rewards.shape == (4,) and rewards.dtype == np.float32
        assert terminations.dtype == truncations.dtype == np.bool_ and np.isfinite(rewards).all()
        assert infos["uncertainty"].shape == (4,) and infos["_uncertainty"].all()
        done = terminations | truncations
        if done.any():
            assert np.array_equal(infos["_final_obs"], done)
            assert all((o is None) != d for o, d in zip(infos["final_obs"], done, strict=True))
    assert truncations.all() and not terminations.any() and infos["_final_obs"].all()  # time-out at horizon 3
    with pytest.raises(ValueError, match="no options"):
        env.reset(options={"env_ids": [0]})


def test_next_step_autoreset(make_env, identity_world_model) -> None:
    env = identity_vector_env(make_env, identity_world_model)
    start, _ = env.reset(seed=1)
    for _ in range(3):
        obs, rewards, terminations, truncations, _ = env.step(np.zeros((4, 8), dtype=np.float32))
    assert truncations.all()
    np.testing.assert_allclose(obs, start, atol=1e-5)  # terminal observation (the identity model stays put)
    starts = env.env.start_row.clone()
    obs, rewards, terminations, truncations, infos = env.step(np.zeros((4, 8), dtype=np.float32))
    assert not (rewards.any() or terminations.any() or truncations.any() or infos["_raw_reward"].any())
    np.testing.assert_array_equal(obs, env.env.state.numpy())  # the new start, not stepped
    assert (env.env.start_row == starts).all() and (env.env.episode_length_buf == 0).all()
    _, rewards, *_ = env.step(np.zeros((4, 8), dtype=np.float32))
    assert (rewards != 0).all()
    with pytest.raises(ValueError, match="NEXT_STEP or SAME_STEP"):
        ImaginationVectorEnv(env.env, AutoresetMode.DISABLED)


def test_gymnasium_vector_wrappers_run(make_env, world_model) -> None:
    vector_env = ImaginationVectorEnv(make_env(model=world_model, num_envs=4, horizon=3))
    env = gymnasium.wrappers.vector.RecordEpisodeStatistics(vector_env)
    env = gymnasium.wrappers.vector.NormalizeObservation(gymnasium.wrappers.vector.ClipAction(env))
    env.reset(seed=0)
    episodes = 0
    for _ in range(4):
        *_, infos = env.step(np.full((4, 8), 3.0))
        if "episode" in infos:
            episodes += int(infos["_episode"].sum())
            assert (infos["episode"]["l"][infos["_episode"]] <= 3).all()
    assert episodes >= 4


def test_single_env_view_passes_check_env(make_env, identity_world_model) -> None:
    env = ImaginationSingleEnv(make_env(model=identity_world_model, num_envs=1))
    assert np.isfinite(env.observation_space.low).all()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any gymnasium checker warning fails the test
        check_env(env, skip_render_check=True)
    with pytest.raises(ValueError, match="num_envs=1"):
        ImaginationSingleEnv(make_env(num_envs=2))
