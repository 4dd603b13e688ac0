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

from mopo.imagination.gym_adapter import ImaginationSingleEnv, ImaginationVectorEnv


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


def test_cleanrl_rollout_loop_logs_the_episode_returns(make_env, world_model) -> None:
    """CleanRL's gymnasium-1.x PPO reads the per-env ``RecordEpisodeStatistics`` of a ``SAME_STEP``
    ``SyncVectorEnv``; its rollout loop's reading of ``infos``, copied below, runs on the view with
    ``record_episode_statistics=True``, and logs each finished episode's return: the sum of the rewards the view
    returned for that episode."""
    config = dict(model=world_model, num_envs=4, episode_length=3)
    envs = ImaginationVectorEnv(make_env(**config), AutoresetMode.SAME_STEP, record_episode_statistics=True)
    envs.reset(seed=1)
    envs.action_space.seed(0)
    returns, lengths = np.zeros(4), np.zeros(4, dtype=int)
    expected, logged = [], []
    for _ in range(8):
        # From vwxyzjn/cleanrl, cleanrl/ppo_continuous_action.py (rollout loop; print and writer.add_scalar become
        # logged.append, the lines that feed the rollout buffers are left out, and the noqa keep its lines as written).
        next_obs, reward, terminations, truncations, infos = envs.step(envs.action_space.sample())  # noqa: RUF059
        if "final_info" in infos:
            episodes_over = np.nonzero(infos["final_info"]["_episode"])[0]
            episodic_returns = infos["final_info"]["episode"]["r"][episodes_over]
            episodic_lengths = infos["final_info"]["episode"]["l"][episodes_over]
            for episodic_return, episodic_length in zip(episodic_returns, episodic_lengths):  # noqa: B905
                logged.append((episodic_return, episodic_length))
        # End of the copied lines. SAME_STEP: every step's reward belongs to the episode running in that env.
        returns, lengths = returns + reward, lengths + 1
        done = terminations | truncations
        expected += list(zip(returns[done], lengths[done], strict=True))
        returns[done], lengths[done] = 0.0, 0
    assert len(logged) >= 8 and logged == expected  # exact: the same float64 sums, in the same order
    # Without the option the statistics can only be recorded at the top level, and the loop fails at an episode end.
    plain = ImaginationVectorEnv(make_env(**config), AutoresetMode.SAME_STEP)
    plain.reset(seed=1)
    for _ in range(3):  # an episode ends within the episode length
        *_, infos = plain.step(plain.action_space.sample())
        if "final_info" in infos:
            break
    with pytest.raises(KeyError, match="_episode"):
        infos["final_info"]["_episode"]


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
