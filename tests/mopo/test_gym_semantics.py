"""``ImaginationVectorEnv`` against gymnasium's own ``SyncVectorEnv``, side by side, in every autoreset mode.

The reference is a real ``SyncVectorEnv`` over four one-env imaginations (``ImaginationSingleEnv``); the adapter
is one four-env imagination. Both use the identity world model (every member predicts the current state: no
terminations, no range exits) with episode length 3, so the episode structure is known: only time-outs, every 3 steps.
A partial reset after the first step staggers the episodes (envs 0 and 1 restart, 2 and 3 run on), so that each
step where episodes end has finished and running envs at once. At every step both must return the same info keys,
the same masks, the same dtypes and shapes and the same layout of ``final_obs`` / ``final_info``, under gymnasium's
vector ``RecordEpisodeStatistics``, and, with ``record_episode_statistics=True``, under gymnasium's per-env
``RecordEpisodeStatistics`` around each of the reference's sub-envs.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv, VectorEnv
from gymnasium.wrappers import RecordEpisodeStatistics as PerEnvStatistics
from gymnasium.wrappers.vector import RecordEpisodeStatistics

from mopo.imagination.gym_adapter import ImaginationSingleEnv, ImaginationVectorEnv

NUM_ENVS, HORIZON, STEPS = 4, 3, 9
RESTARTED = np.array([True, True, False, False])
"""Envs restarted by the partial reset after the first step (the others are one step into their episode)."""


def layout(value: Any) -> Any:
    """What gymnasium's semantics fix about an info value: nested keys, dtypes and shapes, mask values, and for
    object arrays which entries are None and the dtype and shape of the others."""
    if isinstance(value, dict):
        return {key: layout(item) for key, item in value.items()}
    if isinstance(value, np.ndarray) and value.dtype == object:
        return ("object", tuple(None if item is None else (item.dtype, item.shape) for item in value))
    if isinstance(value, np.ndarray) and value.dtype == np.bool_:
        return ("bool", tuple(value.tolist()))
    if isinstance(value, np.ndarray):
        return (value.dtype, value.shape)
    return type(value)


def pair(make_env, model, mode: AutoresetMode, per_env: bool = False) -> tuple[VectorEnv, VectorEnv]:
    """(reference SyncVectorEnv, adapter), reset, stepped once and partially reset, then wrapped for statistics by
    gymnasium's vector wrapper; ``per_env``: recorded instead by a per-env wrapper around each reference sub-env and
    by the adapter's ``record_episode_statistics``."""
    config = dict(model=model, episode_length=HORIZON, range_margin=math.inf)

    def single(seed: int) -> gymnasium.Env:
        env = ImaginationSingleEnv(make_env(num_envs=1, seed=seed, **config))
        return PerEnvStatistics(env) if per_env else env

    reference = SyncVectorEnv([lambda i=i: single(i) for i in range(NUM_ENVS)], autoreset_mode=mode)
    adapter = ImaginationVectorEnv(make_env(num_envs=NUM_ENVS, **config), mode, record_episode_statistics=per_env)
    zeros = np.zeros((NUM_ENVS, 8), dtype=np.float32)
    for env in (reference, adapter):
        obs, info = env.reset(seed=0)
        assert info == {} and obs.dtype == np.float32 and obs.shape == (NUM_ENVS, 105)
        env.step(zeros)
        obs, info = env.reset(options={"reset_mask": RESTARTED.copy()})  # a fresh dict: SyncVectorEnv pops it
        assert info == {} and obs.shape == (NUM_ENVS, 105)
    if per_env:
        return reference, adapter
    return RecordEpisodeStatistics(reference), RecordEpisodeStatistics(adapter)


@pytest.mark.parametrize("mode", list(AutoresetMode))
def test_same_infos_as_sync_vector_env(make_env, identity_world_model, mode: AutoresetMode) -> None:
    reference, adapter = pair(make_env, identity_world_model, mode)
    zeros = np.zeros((NUM_ENVS, 8), dtype=np.float32)
    previous = {id(env): None for env in (reference, adapter)}
    reported = np.zeros(NUM_ENVS, dtype=int)
    ends = 0
    for _ in range(STEPS):
        results = [env.step(zeros) for env in (reference, adapter)]
        (_, ref_rewards, ref_terms, ref_truncs, ref_infos), (obs, rewards, terms, truncs, infos) = results
        assert layout(infos) == layout(ref_infos), f"{mode}: infos differ from SyncVectorEnv's"
        assert rewards.dtype == ref_rewards.dtype == np.float64 and obs.dtype == np.float32
        np.testing.assert_array_equal(terms, ref_terms)
        np.testing.assert_array_equal(truncs, ref_truncs)
        assert not terms.any()  # the identity model never leaves a real (healthy, in-range) state
        done = truncs
        for env, (step_obs, *_, step_infos) in zip((reference, adapter), results, strict=True):
            if mode == AutoresetMode.SAME_STEP and done.any():
                terminal = np.stack(step_infos["final_obs"][done])
                assert "episode" not in step_infos["final_info"]  # the vector wrapper writes the top level
            else:
                terminal = step_obs[done]
            if previous[id(env)] is not None:  # identity model: the terminal observation is the last one
                np.testing.assert_allclose(terminal, previous[id(env)][done], atol=1e-5)  # float32 GRU round trip
            previous[id(env)] = step_obs
        if done.any():
            ends += int(done.sum())
            assert infos["_episode"].tolist() == done.tolist()
            lengths = infos["episode"]["l"][done]
            first_of_running = (reported[done] == 0) & ~RESTARTED[done]  # wrapped one step into the episode
            np.testing.assert_array_equal(lengths, HORIZON - first_of_running)
            if mode != AutoresetMode.DISABLED:  # SyncVectorEnv's partial reset clears every env's statistics
                np.testing.assert_array_equal(lengths, ref_infos["episode"]["l"][done])
            reported[done] += 1
            if mode == AutoresetMode.DISABLED:
                for env in (reference, adapter):
                    env.reset(options={"reset_mask": done.copy()})
    assert ends >= 2 * NUM_ENVS and (reported >= 2).all()


@pytest.mark.parametrize("mode", list(AutoresetMode))
def test_per_env_statistics_as_sync_vector_env(make_env, identity_world_model, mode: AutoresetMode) -> None:
    reference, adapter = pair(make_env, identity_world_model, mode, per_env=True)
    zeros = np.zeros((NUM_ENVS, 8), dtype=np.float32)
    reported = np.zeros(NUM_ENVS, dtype=int)
    for _ in range(STEPS):
        (*_, ref_truncs, ref_infos), (*_, truncs, infos) = (env.step(zeros) for env in (reference, adapter))
        assert layout(infos) == layout(ref_infos), f"{mode}: infos differ from SyncVectorEnv's over per-env wrappers"
        np.testing.assert_array_equal(truncs, ref_truncs)
        done = truncs
        if done.any():
            statistics = infos["final_info"] if mode == AutoresetMode.SAME_STEP else infos
            reference_statistics = ref_infos["final_info"] if mode == AutoresetMode.SAME_STEP else ref_infos
            assert statistics["_episode"].tolist() == done.tolist()
            lengths = statistics["episode"]["l"]
            # Per-env wrappers count from the first reset, and a partial reset restarts only the masked envs: every
            # episode is a full one (not so under the vector wrapper, which pair() puts on after the partial reset).
            np.testing.assert_array_equal(lengths[done], HORIZON)
            np.testing.assert_array_equal(lengths, reference_statistics["episode"]["l"])
            assert (statistics["episode"]["t"][done] >= 0).all() and (statistics["episode"]["r"][~done] == 0).all()
            reported[done] += 1
            if mode == AutoresetMode.DISABLED:
                for env in (reference, adapter):
                    env.reset(options={"reset_mask": done.copy()})
    assert (reported >= 2).all()


def test_same_step_done_infos(make_env, identity_world_model) -> None:
    """The layout spelled out at a step where envs 2 and 3 time out and 0 and 1 run on."""
    _, adapter = pair(make_env, identity_world_model, AutoresetMode.SAME_STEP)
    zeros = np.zeros((NUM_ENVS, 8), dtype=np.float32)
    adapter.step(zeros)
    obs, _, _, truncations, infos = adapter.step(zeros)
    assert truncations.tolist() == [False, False, True, True]
    assert set(infos) == {
        *("final_obs", "_final_obs", "final_info", "_final_info", "episode", "_episode"),
        *("raw_reward", "_raw_reward", "penalty", "_penalty", "uncertainty", "_uncertainty"),
    }
    assert [o is None for o in infos["final_obs"]] == [True, True, False, False]
    assert infos["final_obs"][2].dtype == np.float32 and infos["final_obs"][2].shape == (105,)
    assert infos["_final_obs"].tolist() == infos["_final_info"].tolist() == [False, False, True, True]
    final_info = infos["final_info"]
    assert final_info["uncertainty"].dtype == np.float32 and final_info["_uncertainty"].tolist() == [0, 0, 1, 1]
    assert (final_info["raw_reward"][:2] == 0).all() and (infos["raw_reward"][2:] == 0).all()
    assert infos["_raw_reward"].tolist() == [True, True, False, False]  # a reset env's info is its reset info
    np.testing.assert_array_equal(obs[2:], adapter.env.env.get_observations()["policy"][2:].numpy())  # new starts


def test_disabled_needs_a_partial_reset(make_env, identity_world_model) -> None:
    env = ImaginationVectorEnv(
        make_env(model=identity_world_model, num_envs=NUM_ENVS, episode_length=2, range_margin=math.inf), "Disabled"
    )
    assert env.metadata["autoreset_mode"] is AutoresetMode.DISABLED
    first, _ = env.reset(seed=3)
    zeros = np.zeros((NUM_ENVS, 8), dtype=np.float32)
    env.step(zeros)
    terminal, _, _, truncations, _ = env.step(zeros)
    assert truncations.all()
    np.testing.assert_allclose(terminal, first, atol=1e-5)  # float32 GRU round trip of the identity model
    with pytest.raises(RuntimeError, match="reset_mask"):
        env.step(zeros)
    options = {"reset_mask": np.array([True, False, True, False])}
    obs, info = env.reset(options=options)
    assert info == {} and "reset_mask" in options  # the caller's options are left as they were
    np.testing.assert_array_equal(obs[[1, 3]], terminal[[1, 3]])  # untouched envs keep their last observation
    with pytest.raises(RuntimeError, match=r"envs \[1, 3\]"):
        env.step(zeros)
    for bad in (np.zeros(NUM_ENVS, dtype=bool), np.ones(NUM_ENVS), [True] * NUM_ENVS, np.ones(2, dtype=bool)):
        with pytest.raises(ValueError, match="reset_mask"):
            env.reset(options={"reset_mask": bad})
    with pytest.raises(ValueError, match="only the option reset_mask"):
        env.reset(options={"env_ids": [0]})
    with pytest.raises(ValueError, match="autoreset_mode must be one of"):
        ImaginationVectorEnv(env.env, "Sometimes")
