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
    """4 envs of the identity model (no terminations), episode length 3."""
    return ImaginationVectorEnv(make_env(model=model, num_envs=4, episode_length=3, range_margin=math.inf), mode)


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
        assert obs in env.observation_space and rewards.shape == (4,) and rewards.dtype == np.float64
        assert terminations.dtype == truncations.dtype == np.bool_ and np.isfinite(rewards).all()
        done = terminations | truncations
        if not done.all():  # the top-level infos of a finished env are its reset info, {}
            assert infos["uncertainty"].shape == (4,) and infos["_uncertainty"].tolist() == (~done).tolist()
        if done.any():
            assert np.array_equal(infos["_final_obs"], done) and np.array_equal(infos["_final_info"], done)
            assert all((o is None) != d for o, d in zip(infos["final_obs"], done, strict=True))
            assert infos["final_info"]["_uncertainty"].tolist() == done.tolist()
    assert truncations.all() and not terminations.any() and infos["_final_obs"].all()  # time-out at episode length 3
    assert "uncertainty" not in infos  # every env reset: no top-level step info, as SyncVectorEnv
    with pytest.raises(ValueError, match="only the option reset_mask"):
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
    assert not (rewards.any() or terminations.any() or truncations.any())
    assert infos == {}  # every env only restarted: their reset infos are {}, as SyncVectorEnv's
    np.testing.assert_array_equal(obs, env.env.state.numpy())  # the new start, not stepped
    assert (env.env.start_row == starts).all() and (env.env.episode_length_buf == 0).all()
    _, rewards, *_ = env.step(np.zeros((4, 8), dtype=np.float32))
    assert (rewards != 0).all()


def test_gymnasium_vector_wrappers_run(make_env, world_model) -> None:
    vector_env = ImaginationVectorEnv(make_env(model=world_model, num_envs=4, episode_length=3))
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
    start, _ = env.reset(seed=2)
    for _ in range(20):  # episode length 20: the last step times out
        obs, reward, terminated, truncated, info = env.step(np.zeros(8, dtype=np.float32))
    assert truncated and not terminated and isinstance(reward, float)
    assert set(info) == {"raw_reward", "penalty", "uncertainty"} and info["uncertainty"].dtype == np.float32
    np.testing.assert_allclose(obs, start, atol=1e-5)  # the terminal observation (identity model), not a new start
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(np.zeros(8, dtype=np.float32))
    with pytest.raises(ValueError, match="num_envs=1"):
        ImaginationSingleEnv(make_env(num_envs=2))
