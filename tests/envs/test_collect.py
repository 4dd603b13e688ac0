"""A real (tiny) PPO collection with rsl-rl and MuJoCo: the dataset, its agreement with the simulator."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from envs import make_task
from envs.collection.collect import CollectConfig, CollectProgress, collect
from envs.sim.make import make_env
from worldmodel.base.config import load_config
from worldmodel.base.errors import ConfigError
from worldmodel.data.dataset import TrajectoryDataset
from worldmodel.data.format import EndReason

CONFIGS = Path(__file__).resolve().parents[2] / "configs" / "ant"


def tiny_config(**changes: object) -> CollectConfig:
    fields = dict(num_envs=4, iterations=2, num_steps_per_env=40, max_segment_length=30, tensorboard=False, seed=3)
    fields.update(changes)
    return CollectConfig(**fields)  # type: ignore[arg-type]  # test helper, fields are checked by the dataclass


@pytest.fixture(scope="module")
def collection(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, Path, list[CollectProgress]]:
    out = tmp_path_factory.mktemp("collect")
    updates: list[CollectProgress] = []
    summary = collect(tiny_config(), out, progress=updates.append)
    return summary, out, updates


def test_collection_records_every_transition_in_valid_segments(collection) -> None:
    summary, out, updates = collection
    dataset = TrajectoryDataset.open(out / "dataset")
    assert summary["transitions"] == dataset.num_transitions == 2 * 4 * 40
    assert summary["segments"] == dataset.num_segments
    assert dataset.meta.task == "ant" and dataset.meta.has_termination and dataset.meta.provenance["seed"] == 3
    assert dataset.meta.provenance["config"]["num_envs"] == 4
    assert dataset.segment_lengths.max() <= 30 and dataset.segment_lengths.min() >= 2
    task = make_task("ant")
    for i in range(dataset.num_segments):
        segment = dataset.segment(i)
        assert not segment["actions"][-1].any()
        assert not segment["terminated"][:-1].any()
        last = torch.tensor(segment["states"][-1:])
        assert bool(task.terminated(last)[0]) == bool(segment["terminated"][-1])
    last_flags = np.array([dataset.segment(i)["terminated"][-1] for i in range(dataset.num_segments)])
    assert last_flags.any() and (dataset.segment_lengths[~last_flags] == 30).any()  # terminated and cut segments
    assert [u.iteration for u in updates] == [1, 2] and updates[-1].transitions == 320
    rows = [json.loads(line) for line in (out / "behaviour.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == [0, 1] and rows[-1]["transitions"] == 320
    checkpoint = torch.load(out / "ppo_final.pt", weights_only=True)
    assert {"actor_state_dict", "critic_state_dict"} <= set(checkpoint)


def test_stored_transitions_agree_with_the_simulator(collection) -> None:
    _, out, _ = collection
    dataset = TrajectoryDataset.open(out / "dataset")
    task = make_task("ant")
    env = make_env(task, seed=0)
    worst_one_step, worst_open_loop, reward_errors = 0.0, 0.0, []
    for i in range(dataset.num_segments):
        segment = dataset.segment(i)
        states, actions = segment["states"], segment["actions"]
        for t in range(len(states) - 1):  # one step from every stored state
            task.set_state(env, states[t])
            obs, reward, *_ = env.step(actions[t])
            worst_one_step = max(worst_one_step, float(np.abs(obs - states[t + 1]).max()))
            reward_errors.append(abs(float(reward) - float(segment["rewards"][t])))
        task.set_state(env, states[0])  # open loop over the first 10 steps
        for t in range(min(10, len(states) - 1)):
            obs, *_ = env.step(actions[t])
            worst_open_loop = max(worst_open_loop, float(np.abs(obs - states[t + 1]).max()))
    # Tolerances: states are stored as float32 (rounding ~1e-6 on values up to ~10) and MuJoCo's solver
    # warm start differs after set_state; measured ~1e-6 for one step. Open loop, the differences grow
    # through contacts, so 10 steps get 1e-3. A shifted row or a wrong action gives errors >= 1e-2.
    assert worst_one_step < 1e-4, worst_one_step
    # The stored reward is the simulator's. Replayed after set_state, Ant's forward term (torso x displacement / dt)
    # inherits the solver's warm-start difference through contacts: measured median 6e-4, max 0.06 over 320 steps.
    # Rewards stored one row off would differ by 0.58 in median (measured step-to-step change of the reward).
    assert np.median(reward_errors) < 3e-3 and max(reward_errors) < 0.15, (np.median(reward_errors), max(reward_errors))


def test_end_reasons_and_rewards_agree_with_the_stream(collection) -> None:
    _, out, _ = collection
    dataset = TrajectoryDataset.open(out / "dataset")
    reasons = dataset.segment_end_reasons
    last = dataset.segment_starts + dataset.segment_lengths - 1
    np.testing.assert_array_equal(dataset.terminated[last], reasons == EndReason.TERMINATED)
    assert (dataset.segment_lengths[reasons == EndReason.SEGMENT_CAP] == 30).all()
    assert (reasons == EndReason.SEGMENT_CAP).any() and (reasons == EndReason.TERMINATED).any()
    assert (reasons == EndReason.COLLECTION_END).sum() <= 4 and not (reasons == EndReason.TIME_OUT).any()  # 80 < 1000
    assert not dataset.rewards[last].any(), "the last row of a segment has no step"
    # behaviour.jsonl averages the same rewards per iteration (equal step counts), computed from the live stream.
    steps = [json.loads(line)["mean_step_reward"] for line in (out / "behaviour.jsonl").read_text().splitlines()]
    stored = np.delete(dataset.rewards, last).astype(np.float64)
    assert abs(stored.mean() - np.mean(steps)) < 1e-5  # float32 storage of rewards of ~1


def test_same_seed_same_dataset_and_refusal_to_overwrite(collection, tmp_path: Path) -> None:
    _, out, _ = collection
    again = collect(tiny_config(), tmp_path / "again")
    first, second = TrajectoryDataset.open(out / "dataset"), TrajectoryDataset.open(again["dataset"])
    np.testing.assert_array_equal(first.segment_lengths, second.segment_lengths)
    np.testing.assert_array_equal(first.states, second.states)
    np.testing.assert_array_equal(first.actions, second.actions)
    with pytest.raises(FileExistsError, match="overwrite"):
        collect(tiny_config(), tmp_path / "again")


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"num_envs": 0}, "num_envs must be an integer >= 1, got 0"),
        ({"iterations": 0}, "iterations must be an integer >= 1, got 0"),
        ({"max_segment_length": 1}, "max_segment_length must be an integer >= 2, got 1"),
        ({"task": "nope"}, "unknown task 'nope'"),
        ({"torch_threads": -1}, "torch_threads"),
    ],
)
def test_bad_config_values_are_named(changes: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        tiny_config(**changes)


def test_shipped_configs_load_with_the_documented_sizes() -> None:
    quick = load_config(CollectConfig, CONFIGS / "collect.yaml")
    paper = load_config(CollectConfig, CONFIGS / "collect_paper.yaml")
    assert 95_000 <= quick.total_transitions <= 110_000
    assert paper.total_transitions == 6_000_000
    with pytest.raises(ConfigError, match="unknown key"):
        load_config(CollectConfig, CONFIGS / "collect.yaml", ["ppo.gama=0.9"])
