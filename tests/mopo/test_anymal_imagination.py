"""ANYmal-D in imagination: the task context (commands, previous action, air time) and the contact head.

A tiny real ANYmal-D dataset (rsl-rl PPO in the MuJoCo task, contacts and termination logged) and a tiny
random-weight world model with a contact and a termination head; the expectations are recomputed by hand from
the model's own step and the task's own reward.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import itertools
from pathlib import Path

import numpy as np
import pytest
import torch

from envs import make_task
from envs.collection.collect import CollectConfig, collect
from envs.tasks.anymal import AnymalContext
from envs.tasks.anymal_physics import CONTACT_NAMES
from envs.tasks.task import Task
from mopo.evaluation.backends import WorldModelBackend
from mopo.evaluation.sim_evaluator import SimEvalConfig, SimEvaluator
from mopo.imagination.config import ImaginationConfig
from mopo.imagination.data import ImaginationData, load_imagination_data
from mopo.imagination.env import ImaginationEnv
from mopo.imagination.events import EventsConfig
from mopo.imagination.starts import start_rows
from tests.mopo.test_imagination import assert_a_restored_env_steps_on_exactly
from worldmodel.base.config import to_dict
from worldmodel.base.errors import ConfigError
from worldmodel.base.io import atomic_torch_save
from worldmodel.data.dataset import TrajectoryDataset
from worldmodel.data.normalizer import Normalizer
from worldmodel.data.windows import DataConfig, WindowData, split_segments
from worldmodel.model.network import ModelConfig, WorldModel
from worldmodel.run.checkpoint import CHECKPOINT_FORMAT, LoadedWorldModel

HISTORY = 16
FEET = [i for i, name in enumerate(CONTACT_NAMES) if name.endswith("_FOOT")]
COMMAND = slice(9, 12)
"""Columns of the command in ANYmal's policy observation (the observation table of ``AnymalTask``)."""


@pytest.fixture(scope="session")
def anymal_task() -> Task:
    return make_task("anymal")


@pytest.fixture(scope="session")
def anymal_dataset(tmp_path_factory: pytest.TempPathFactory) -> TrajectoryDataset:
    """8 envs x 2 PPO iterations x 64 steps of ANYmal-D, in segments of at most 48 rows."""
    out = tmp_path_factory.mktemp("anymal_collect")
    config = CollectConfig(
        task="anymal", num_envs=8, iterations=2, num_steps_per_env=64, max_segment_length=48, tensorboard=False, seed=1
    )
    config.actor.init_std = 0.5
    summary = collect(config, out)
    return TrajectoryDataset.open(Path(summary["dataset"]))


@pytest.fixture(scope="session")
def anymal_windows(anymal_dataset: TrajectoryDataset) -> WindowData:
    train_ids, _ = split_segments(anymal_dataset.num_segments, 0.1, 0)
    normalizer = Normalizer.fit(anymal_dataset, train_ids, "passthrough")
    return WindowData(anymal_dataset, train_ids, normalizer, HISTORY, HISTORY, HISTORY, "cpu")


@pytest.fixture(scope="session")
def anymal_world_model(anymal_dataset: TrajectoryDataset, anymal_windows: WindowData) -> LoadedWorldModel:
    """A tiny random-weight ensemble (1 x 32 GRU, 3 heads) with the 8-flag contact and the termination head."""
    torch.manual_seed(0)
    config = ModelConfig(hidden_size=32, num_layers=1, num_heads=3, head_hidden=[32])
    meta = anymal_dataset.meta
    model = WorldModel(config, meta.state_dim, meta.action_dim, meta.contact_dim, meta.has_termination).eval()
    data = DataConfig(
        path=str(anymal_dataset.path), history=HISTORY, forecast=HISTORY, stride=HISTORY, constant_dims="passthrough"
    )
    return LoadedWorldModel(model, anymal_windows.normalizer, meta, {"data": to_dict(data)}, Path("random-weights"))


@pytest.fixture(scope="session")
def anymal_checkpoint(anymal_world_model: LoadedWorldModel, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The tiny model as a checkpoint file (what ``mopo train-wm`` writes, without the optimizer)."""
    loaded = anymal_world_model
    state = {
        "format": CHECKPOINT_FORMAT,
        "config": loaded.config,
        "model_config": to_dict(loaded.model.config),
        "model": loaded.model.state_dict(),
        "normalizer": loaded.normalizer.state_dict(),
        "dataset_meta": dataclasses.asdict(loaded.meta),
    }
    return atomic_torch_save(tmp_path_factory.mktemp("anymal_wm") / "checkpoint.pt", state)


def make_env(world_model: LoadedWorldModel, task: Task, windows: WindowData, **changes: object) -> ImaginationEnv:
    fields: dict[str, object] = dict(num_envs=6, episode_length=20, history=HISTORY, device="cpu", termination="either")
    fields.update(changes)
    return ImaginationEnv(ImaginationConfig(**fields), world_model, task, windows)  # type: ignore[arg-type]


def test_step_uses_the_contact_head_and_the_context_before_the_step(
    anymal_world_model, anymal_task, anymal_windows
) -> None:
    env = make_env(anymal_world_model, anymal_task, anymal_windows)
    assert isinstance(env.context, AnymalContext)
    observation = env.get_observations()["policy"]
    torch.testing.assert_close(observation, anymal_task.policy_observation(env.state, context=env.context))
    torch.testing.assert_close(observation[:, COMMAND], env.context.command)
    assert env.context.command.abs().sum() > 0  # drawn, not the zero default

    before = copy.deepcopy(env.context)
    state, hidden = env.state.clone(), env.hidden.clone()
    actions = torch.randn(env.num_envs, env.num_actions, generator=torch.Generator().manual_seed(2))
    _, _, dones, extras = env.step(actions)

    normalizer = anymal_world_model.normalizer
    prediction, _ = anymal_world_model.model.step(
        hidden, normalizer.normalize_states(state), normalizer.normalize_actions(extras["action"])
    )
    expected_contacts = (torch.sigmoid(prediction.contact_logits.mean(dim=0)) > 0.5).float()
    torch.testing.assert_close(extras["contacts"], expected_contacts)
    expected_reward, _ = anymal_task.reward(
        state, extras["action"], extras["next_state"], context=before, contacts=expected_contacts
    )
    torch.testing.assert_close(extras["raw_reward"], expected_reward)

    alive = ~dones.bool()  # envs that did not reset keep the advanced context
    torch.testing.assert_close(env.context.previous_action[alive], extras["action"][alive])
    feet_down = expected_contacts[:, FEET] > 0.5
    expected_air = torch.where(feet_down, torch.zeros_like(before.air_time), before.air_time + anymal_task.dt)
    torch.testing.assert_close(env.context.air_time[alive], expected_air[alive])
    torch.testing.assert_close(env.context.command[alive], before.command[alive])


def test_reset_restarts_the_context_of_those_envs_only(anymal_world_model, anymal_task, anymal_windows) -> None:
    env = make_env(anymal_world_model, anymal_task, anymal_windows)
    env.step(torch.zeros(env.num_envs, env.num_actions))
    before = copy.deepcopy(env.context)
    rows = start_rows(anymal_windows.dataset, anymal_windows.segment_ids, HISTORY)[:2]
    histories = anymal_windows.rows(rows, HISTORY)
    ids = torch.tensor([1, 4])
    env.reset(ids, histories)

    others = torch.tensor([0, 2, 3, 5])
    for name in ("command", "command_time_left", "previous_action", "air_time"):
        torch.testing.assert_close(getattr(env.context, name)[others], getattr(before, name)[others])
    assert not torch.equal(env.context.command[ids], before.command[ids])  # fresh draws
    torch.testing.assert_close(env.context.command_time_left[ids], torch.full((2,), 10.0))
    data_actions = anymal_world_model.normalizer.denormalize_actions(histories.actions[:, -2])
    torch.testing.assert_close(env.context.previous_action[ids], data_actions)
    feet = histories.contacts[..., FEET].numpy()  # (2, H, 4)
    expected = np.zeros((2, 4))
    for env_index in range(2):
        for foot in range(4):
            rows_in_air = 0
            while rows_in_air < HISTORY and feet[env_index, HISTORY - 1 - rows_in_air, foot] <= 0.5:
                rows_in_air += 1
            expected[env_index, foot] = rows_in_air * anymal_task.dt
    np.testing.assert_allclose(env.context.air_time[ids].numpy(), expected, atol=1e-6)


def test_a_restored_state_carries_the_context_and_its_draws(
    anymal_world_model, anymal_task, anymal_windows, tmp_path: Path
) -> None:
    """Commands, previous actions, air times and the context's generator come back with the state (the episodes are
    shortened so that resets draw new commands during the check)."""
    make = functools.partial(make_env, anymal_world_model, anymal_task, anymal_windows, episode_length=3)
    assert_a_restored_env_steps_on_exactly(make, tmp_path / "state.pt")


def test_a_model_without_contact_head_is_refused(anymal_world_model, anymal_task, anymal_windows) -> None:
    blind = copy.deepcopy(anymal_world_model)
    meta = anymal_world_model.meta
    blind.model = WorldModel(blind.model.config, meta.state_dim, meta.action_dim, 0, True)
    with pytest.raises(ConfigError, match="contact head"):
        make_env(blind, anymal_task, anymal_windows)


@pytest.fixture(scope="module")
def anymal_data(anymal_world_model) -> ImaginationData:
    return load_imagination_data(anymal_world_model, "cpu")


class RecordingPolicy(torch.nn.Module):
    """tanh of a fixed random linear map; remembers every observation it saw."""

    def __init__(self, observation_dim: int, action_dim: int) -> None:
        super().__init__()
        generator = torch.Generator().manual_seed(3)
        self.weight = torch.nn.Parameter(0.1 * torch.randn(observation_dim, action_dim, generator=generator))
        self.seen: list[torch.Tensor] = []

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        self.seen.append(obs.clone())
        return torch.tanh(obs @ self.weight)


def test_oracle_gap_is_zero_for_anymal(anymal_world_model, anymal_data, anymal_task) -> None:
    config = SimEvalConfig(num_starts=4, horizon=12, seed=1)
    imagination = ImaginationConfig(history=HISTORY, device="cpu", termination="either")
    oracle = SimEvaluator.from_world_model(
        config, imagination, anymal_world_model, anymal_data, anymal_task, oracle=True
    )
    result = oracle.evaluate(RecordingPolicy(anymal_task.observation_dim, anymal_task.action_dim))
    oracle.close()
    assert result.gap["return"] == pytest.approx(0.0, abs=1e-5 * max(abs(result.simulated["return_mean"]), 1.0))
    assert result.state_rmse["mean"] == pytest.approx(0.0, abs=1e-6)
    assert "native_return_mean" not in result.simulated  # the simulator's own commands are not the evaluator's
    terms = result.gap["by_term"]
    assert set(terms) == set(result.simulated["term_returns"]) and len(terms) == 10  # Isaac Lab's ten terms
    assert max(abs(value) for value in terms.values()) <= 1e-5 * max(abs(result.simulated["return_mean"]), 1.0)


def test_the_gap_splits_into_the_reward_terms(anymal_world_model, anymal_data, anymal_task) -> None:
    """In a world model the per-term gaps are not all zero, and they add up to the return gap (the terms sum to the
    reward step by step, so only float rounding separates the two sums)."""
    config = SimEvalConfig(num_starts=4, horizon=12, seed=1)
    imagination = ImaginationConfig(history=HISTORY, device="cpu", termination="either")
    evaluator = SimEvaluator.from_world_model(config, imagination, anymal_world_model, anymal_data, anymal_task)
    result = evaluator.evaluate(RecordingPolicy(anymal_task.observation_dim, anymal_task.action_dim))
    evaluator.close()
    terms = result.gap["by_term"]
    assert sum(terms.values()) == pytest.approx(result.gap["return"], rel=1e-4, abs=1e-6)
    assert max(abs(value) for value in terms.values()) > 1e-6
    for side in (result.imagined, result.simulated):
        assert sum(side["term_returns"].values()) == pytest.approx(side["return_mean"], rel=1e-4, abs=1e-6)


def test_both_sides_see_the_same_commands(anymal_world_model, anymal_data, anymal_task) -> None:
    config = SimEvalConfig(num_starts=4, horizon=12, seed=1)
    imagination = ImaginationConfig(history=HISTORY, device="cpu", termination="either")
    evaluator = SimEvaluator.from_world_model(config, imagination, anymal_world_model, anymal_data, anymal_task)
    policy = RecordingPolicy(anymal_task.observation_dim, anymal_task.action_dim)
    imagined = evaluator.rollout(evaluator.imagination, policy)
    imagined_obs, policy.seen = policy.seen, []
    simulated = evaluator.rollout(evaluator.simulator, policy)
    evaluator.close()
    for seen_imagined, seen_simulated in zip(imagined_obs, policy.seen, strict=True):
        torch.testing.assert_close(seen_imagined[:, COMMAND], seen_simulated[:, COMMAND])
    assert imagined_obs[0][:, COMMAND].abs().sum() > 0
    assert torch.isfinite(imagined.rewards).all() and torch.isfinite(simulated.rewards).all()


# ----------------------------------------------------------------------------------------------------------
# training events (mopo/imagination/events.py): command resampling, pushes, observation noise
# ----------------------------------------------------------------------------------------------------------


def _per_head(loaded: LoadedWorldModel) -> LoadedWorldModel:
    """The same weights with member streams (``feedback=per_head``): pushes must reach every member's fed state."""
    config = dataclasses.replace(loaded.model.config, feedback="per_head")
    meta = loaded.meta
    model = WorldModel(config, meta.state_dim, meta.action_dim, meta.contact_dim, meta.has_termination).eval()
    model.load_state_dict(loaded.model.state_dict())
    return dataclasses.replace(loaded, model=model)


def _events_env(world_model, task, windows, **events: object) -> ImaginationEnv:
    # range_margin=inf and the task's termination only: the random-weight model's steps are all accepted, so the
    # envs compared below do not reset during the few steps the tests take (checked where it matters).
    return make_env(
        world_model, task, windows, termination="task", range_margin=float("inf"), events=EventsConfig(**events)
    )


def test_commands_are_resampled_inside_episodes_at_the_configured_interval(
    anymal_world_model, anymal_task, anymal_windows
) -> None:
    env = _events_env(anymal_world_model, anymal_task, anymal_windows, command_resampling_steps=[3, 3])
    commands, alive = [env.context.command.clone()], torch.ones(env.num_envs, dtype=torch.bool)
    for _ in range(6):
        _, _, dones, _ = env.step(torch.zeros(env.num_envs, env.num_actions))
        alive &= ~dones.bool()
        commands.append(env.context.command.clone())
    assert alive.any()
    changed = [bool((after[alive] != before[alive]).all()) for before, after in itertools.pairwise(commands)]
    # every env draws a new command after steps 3 and 6 and keeps it otherwise (the task's own 10 s never fire here)
    assert changed == [False, False, True, False, False, True]


def test_pushes_offset_the_planar_velocity_of_the_observed_and_every_fed_state(
    anymal_world_model, anymal_task, anymal_windows
) -> None:
    model = _per_head(anymal_world_model)
    pushed = _events_env(model, anymal_task, anymal_windows, push_interval_steps=[2, 2], push_velocity=0.5)
    plain = _events_env(model, anymal_task, anymal_windows)
    actions = torch.randn(pushed.num_envs, pushed.num_actions, generator=torch.Generator().manual_seed(3))
    for step in range(2):
        _, _, dones_pushed, _ = pushed.step(actions)
        _, _, dones_plain, _ = plain.step(actions)
        assert not (dones_pushed.any() or dones_plain.any())
        if step == 0:  # no push yet: identical
            torch.testing.assert_close(pushed.state, plain.state)
    offset = pushed.state - plain.state
    dims = list(anymal_task.push_dims)
    assert (offset[:, dims].abs() <= 0.5).all() and (offset[:, dims].abs() > 0).all()
    torch.testing.assert_close(offset[:, 2:], torch.zeros_like(offset[:, 2:]))
    std = model.normalizer.state_std[dims]
    fed_offset = pushed.rollout.fed - plain.rollout.fed  # (E, N, D), normalized
    torch.testing.assert_close(fed_offset[..., dims], (offset[:, dims] / std).expand_as(fed_offset[..., dims]))
    torch.testing.assert_close(fed_offset[..., 2:], torch.zeros_like(fed_offset[..., 2:]))


def test_observation_noise_changes_only_the_observation_within_the_task_widths(
    anymal_world_model, anymal_task, anymal_windows
) -> None:
    noisy = _events_env(anymal_world_model, anymal_task, anymal_windows, observation_noise=1.0)
    plain = _events_env(anymal_world_model, anymal_task, anymal_windows)
    actions = torch.randn(noisy.num_envs, noisy.num_actions, generator=torch.Generator().manual_seed(4))
    observed_noisy, reward_noisy, _, _ = noisy.step(actions)
    observed_plain, reward_plain, _, _ = plain.step(actions)
    torch.testing.assert_close(noisy.state, plain.state)
    torch.testing.assert_close(reward_noisy, reward_plain)
    noise = observed_noisy["policy"] - observed_plain["policy"]
    widths = anymal_task.observation_noise()
    assert (noise.abs() <= widths + 1e-6).all()  # 1e-6: float32 round-off of obs + noise - obs
    assert (noise[:, widths > 0].abs() > 0).all()
    torch.testing.assert_close(noise[:, widths == 0], torch.zeros_like(noise[:, widths == 0]))


def test_a_restored_state_carries_the_events_countdowns_and_draws(
    anymal_world_model, anymal_task, anymal_windows, tmp_path: Path
) -> None:
    """The reference's events (configs/anymal/mopo_imagination_reference.yaml) at a tiny scale, with member streams
    for the pushes: command resampling, pushes and observation noise all fire between the save and the end of the
    check, and both envs run on alike; the countdowns and the events' generator are part of the state."""
    events = dict(command_resampling_steps=[1, 3], push_interval_steps=[1, 2], push_velocity=0.5, observation_noise=1.0)
    make = functools.partial(
        make_env,
        _per_head(anymal_world_model),
        anymal_task,
        anymal_windows,
        episode_length=4,
        seed=5,
        events=EventsConfig(**events),
    )
    assert_a_restored_env_steps_on_exactly(make, tmp_path / "state.pt")
    env, fresh = make(), make()
    for _ in range(3):
        env.step(torch.zeros(env.num_envs, env.num_actions))
    moved, initial = env.state_dict()["events"], fresh.state_dict()["events"]
    assert set(moved) == {"command_left", "push_left", "generator"}
    assert not torch.equal(moved["generator"], initial["generator"])
    assert not torch.equal(moved["command_left"], initial["command_left"])


def test_evaluations_run_the_model_without_training_events(anymal_world_model, anymal_task, anymal_windows) -> None:
    events = EventsConfig(command_resampling_steps=[1, 2], push_interval_steps=[1, 1], observation_noise=1.0)
    config = ImaginationConfig(num_envs=4, history=HISTORY, device="cpu", events=events)
    backend = WorldModelBackend(config, anymal_world_model, anymal_task, anymal_windows, None, 4)
    assert not backend.env.events.active
