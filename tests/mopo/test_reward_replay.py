"""Reward replay on real tiny collections: the data's own rewards replay, altered ones are caught, and the reward on a
world model's predictions is compared with the data's under the same context.

ANYmal-D (``test_anymal_imagination``'s collection: 8 envs x 128 steps in segments of at most 48 rows) records no
velocity command, so its replay is checked term by term against the simulator's own log of each term's mean; Ant
(``conftest``'s collection) has no drawn context, so its total is checked row by row against the recorded reward.
"""

from __future__ import annotations

import copy
import itertools
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from envs import make_task
from mopo.cli.main import main
from mopo.diagnostics.replay_data import MAX_RELATIVE_ERROR, MIN_CORRELATION, episode_chains, replay_dataset
from mopo.diagnostics.replay_model import replay_world_model
from mopo.imagination.data import load_imagination_data
from tests.mopo import test_anymal_imagination as shared
from worldmodel.data.dataset import TrajectoryDataset
from worldmodel.data.format import EndReason

anymal_task = shared.anymal_task
anymal_dataset = shared.anymal_dataset
anymal_windows = shared.anymal_windows
anymal_world_model = shared.anymal_world_model
anymal_checkpoint = shared.anymal_checkpoint

FLOAT32_ROWS = 1e-6
"""Relative error allowed between a replayed term's mean and the simulator's log of it: the simulator computed the
terms in float64 from float64 states, the dataset stores float32 rows (measured: 5e-9)."""


def altered_copy(dataset: TrajectoryDataset, folder: Path, alter) -> TrajectoryDataset:
    """A copy of the dataset's collection (dataset and behaviour.jsonl) whose recorded rewards ``alter`` changed."""
    copied = shutil.copytree(Path(dataset.path).parent, folder / "collection")
    rewards = np.fromfile(copied / "dataset" / "rewards.f32", dtype="<f4")
    alter(rewards).astype("<f4").tofile(copied / "dataset" / "rewards.f32")
    return TrajectoryDataset.open(copied / "dataset")


def test_cut_segments_are_chained_back_into_episodes(anymal_dataset) -> None:
    chains = episode_chains(anymal_dataset)
    cut = int((anymal_dataset.segment_end_reasons == EndReason.SEGMENT_CAP).sum())
    assert cut > 0 and len(chains) == anymal_dataset.num_segments - cut  # every cut segment found its continuation
    assert sorted(segment for chain in chains for segment in chain) == list(range(anymal_dataset.num_segments))
    starts, lengths = anymal_dataset.segment_starts, anymal_dataset.segment_lengths
    for chain in chains:
        for before, after in itertools.pairwise(chain):
            assert anymal_dataset.segment_end_reasons[before] == EndReason.SEGMENT_CAP
            last = starts[before] + lengths[before] - 1
            np.testing.assert_array_equal(anymal_dataset.states[last], anymal_dataset.states[starts[after]])


def test_anymal_replays_every_term_it_can_and_names_the_command(anymal_dataset, anymal_task) -> None:
    report = replay_dataset(anymal_dataset, anymal_task, seed=0)
    assert report["transitions"] == anymal_dataset.num_transitions and report["agrees"] is True
    assert "velocity command" in report["drawn_context"]
    replayable = {name for name, term in report["terms"].items() if term["replayable"]}
    assert replayable == {
        "lin_vel_z_l2",
        "ang_vel_xy_l2",
        "dof_torques_l2",
        "dof_acc_l2",
        "action_rate_l2",
        "undesired_contacts",
        "flat_orientation_l2",
    }
    for name in replayable:  # previous action and air time carried across the cuts, else action_rate would be off
        term = report["terms"][name]
        assert term["replayed_mean"] == pytest.approx(term["simulator_log_mean"], rel=FLOAT32_ROWS, abs=1e-12), name
    total = report["total"]
    assert total["recorded_mean"] == pytest.approx(total["simulator_log_mean"], rel=FLOAT32_ROWS)
    assert not total["replayable"] and total["correlation"] is None  # the command is not recorded
    # The declared terms are exactly those that read the drawn context: another draw moves only them.
    other = replay_dataset(anymal_dataset, anymal_task, seed=1)
    moved = {name for name in report["terms"] if other["terms"][name] != report["terms"][name]}
    assert {"track_lin_vel_xy_exp", "track_ang_vel_z_exp"} <= moved <= set(anymal_task.drawn_context_terms)


def test_altered_anymal_rewards_are_detected(anymal_dataset, anymal_task, tmp_path) -> None:
    altered = altered_copy(anymal_dataset, tmp_path, lambda rewards: 1.5 * rewards)
    report = replay_dataset(altered, anymal_task, seed=0)
    recorded = "recorded reward: mean against the simulator's log"
    assert report["agrees"] is False and report["checks"][recorded] is False
    assert all(passed for name, passed in report["checks"].items() if name != recorded)  # the replay itself holds


def test_ant_total_replays_row_by_row_and_a_shuffle_is_detected(ant_dataset, tmp_path) -> None:
    task = make_task("ant")
    report = replay_dataset(ant_dataset, task, seed=0)
    total = report["total"]
    # Ant's forward term is the mean of the two recorded velocities, gymnasium's the exact displacement / dt
    assert total["replayable"] and report["agrees"] is True
    assert total["correlation"] >= MIN_CORRELATION and total["relative_error"] <= MAX_RELATIVE_ERROR
    assert total["recorded_mean"] == pytest.approx(total["simulator_log_mean"], rel=FLOAT32_ROWS)
    shuffled = altered_copy(ant_dataset, tmp_path, lambda rewards: np.random.default_rng(0).permutation(rewards))
    caught = replay_dataset(shuffled, task, seed=0)
    assert caught["agrees"] is False and caught["total"]["correlation"] < 0.5
    assert not caught["checks"]["total: row by row against the recorded reward"]


def test_the_identity_model_and_the_data_share_the_context(anymal_world_model, anymal_task) -> None:
    """A model that predicts the current state: its joint accelerations are 0 (relative error exactly 1 against the
    data's), and its action-rate term is the data's (same actions, same previous actions: relative error 0)."""
    identity = copy.deepcopy(anymal_world_model)
    with torch.no_grad():
        identity.model.head[-1].weight.zero_()
        identity.model.head[-1].bias.zero_()
    data = load_imagination_data(identity, "cpu")
    report = replay_world_model(identity, data, anymal_task, [1, 8, 32, 160], "train", 64, 16, seed=0)
    assert report["left_out_steps"] == [160] and report["compared_with_recorded"] is False
    assert [(band["first_step"], band["last_step"]) for band in report["bands"]] == [(1, 1), (2, 8), (9, 32)]
    for band in report["bands"]:
        assert band["samples"] == report["windows"] * (band["last_step"] - band["first_step"] + 1)
        acceleration, rate = band["terms"]["dof_acc_l2"], band["terms"]["action_rate_l2"]
        # 0 up to the float32 round trip of the real start state through the normalizer (step 1)
        assert acceleration["predicted_mean"] == pytest.approx(0.0, abs=1e-12)
        assert acceleration["relative_error"] == pytest.approx(1.0, abs=1e-6)
        assert rate["relative_error"] == 0.0
        assert band["total_vs_recorded"] is None


def test_the_data_side_of_a_window_is_the_recorded_transition(world_model, task) -> None:
    """Ant's data replay along the windows against the recorded reward of the same rows: off by one row, the
    correlation would fall far below the row-by-row replay's."""
    data = load_imagination_data(world_model, "cpu")
    report = replay_world_model(world_model, data, task, [1, 4, 16], "train", 64, 16, seed=0)
    assert report["compared_with_recorded"] is True and report["left_out_steps"] == []
    for band in report["bands"]:
        assert band["data_vs_recorded"]["correlation"] >= MIN_CORRELATION, band["data_vs_recorded"]
        assert band["total_vs_recorded"]["samples"] == band["samples"]


def test_reward_replay_command_writes_json_and_tables(anymal_checkpoint, ant_dataset, tmp_path) -> None:
    out = tmp_path / "replay.json"
    args = ["reward-replay", f"world_model={anymal_checkpoint}", "device=cpu", "split=train", f"out={out}"]
    assert main(args) == 0
    report = json.loads(out.read_text())
    assert report["data"]["agrees"] is True and len(report["world_model"]["bands"]) == 3
    tables = out.with_suffix(".md").read_text()
    assert "not replayable (reads the drawn context)" in tables and "| 2–8 |" in tables
    # Ant, the data alone: the recorded reward row by row
    ant_out = tmp_path / "ant.json"
    assert main(["reward-replay", f"dataset={ant_dataset.path}", f"out={ant_out}"]) == 0
    assert "row by row: corr" in ant_out.with_suffix(".md").read_text()
