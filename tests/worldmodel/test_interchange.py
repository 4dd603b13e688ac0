"""D4RL-style dict (.npz / HDF5) and Minari: hand-checked layout, round trips, old datasets, bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from worldmodel.data.dataset import TrajectoryDataset
from worldmodel.data.format import DatasetError, DatasetMeta, EndReason
from worldmodel.data.interchange import (
    END_REASON_KEY,
    from_d4rl,
    load_d4rl,
    read_segments,
    save_d4rl,
    to_d4rl,
    write_segments,
)
from worldmodel.data.writer import DatasetWriter

STATE_DIM, ACTION_DIM = 3, 2
REASONS = [EndReason.TERMINATED, EndReason.SEGMENT_CAP, EndReason.TIME_OUT, EndReason.COLLECTION_END]


def make_meta(rewards: bool = True, end_reasons: bool = True, contact_dim: int = 0) -> DatasetMeta:
    return DatasetMeta(
        task="dummy",
        state_dim=STATE_DIM,
        action_dim=ACTION_DIM,
        layout={"position": (0, STATE_DIM)},
        contact_dim=contact_dim,
        has_termination=True,
        has_rewards=rewards,
        has_end_reasons=end_reasons,
    )


def write(path: Path, lengths: list[int], meta: DatasetMeta) -> TrajectoryDataset:
    rng = np.random.default_rng(0)
    with DatasetWriter(path, meta) as writer:
        for length, reason in zip(lengths, REASONS, strict=False):
            flags = np.zeros(length, dtype=bool)
            flags[-1] = reason == EndReason.TERMINATED
            writer.append_segment(
                rng.normal(size=(length, STATE_DIM)),
                rng.normal(size=(length, ACTION_DIM)),
                terminated=flags,
                contacts=rng.integers(0, 2, (length, meta.contact_dim)) if meta.contact_dim else None,
                rewards=rng.normal(size=length) if meta.has_rewards else None,
                end_reason=reason if meta.has_end_reasons else None,
            )
    return TrajectoryDataset.open(path)


def assert_same(first: TrajectoryDataset, second: TrajectoryDataset) -> None:
    for name in ("segment_lengths", "states", "actions", "rewards", "terminated", "contacts", "segment_end_reasons"):
        np.testing.assert_array_equal(getattr(first, name), getattr(second, name), err_msg=name)


def test_d4rl_dict_by_hand(tmp_path: Path) -> None:
    dataset = write(tmp_path / "d", [3, 2, 4], make_meta())
    arrays = to_d4rl(dataset)
    # Rows 0-2 | 3-4 | 5-8: transitions are every row but each segment's last: 2 + 1 + 3 = 6.
    np.testing.assert_array_equal(arrays["observations"], dataset.states[[0, 1, 3, 5, 6, 7]])
    np.testing.assert_array_equal(arrays["next_observations"], dataset.states[[1, 2, 4, 6, 7, 8]])
    np.testing.assert_array_equal(arrays["actions"], dataset.actions[[0, 1, 3, 5, 6, 7]])
    np.testing.assert_array_equal(arrays["rewards"], dataset.rewards[[0, 1, 3, 5, 6, 7]])
    np.testing.assert_array_equal(arrays["terminals"], [0, 1, 0, 0, 0, 0])
    np.testing.assert_array_equal(arrays["timeouts"], [0, 0, 1, 0, 0, 1])
    np.testing.assert_array_equal(arrays[END_REASON_KEY], [0, 1, 3, 0, 0, 2])


@pytest.mark.parametrize("suffix", [".npz", ".hdf5"])
def test_file_round_trip_is_exact(tmp_path: Path, suffix: str) -> None:
    if suffix == ".hdf5":
        pytest.importorskip("h5py")
    dataset = write(tmp_path / "d", [3, 2, 4, 5], make_meta())
    file = save_d4rl(to_d4rl(dataset), tmp_path / f"x{suffix}")
    back = write_segments(tmp_path / "back", dataset.meta, from_d4rl(load_d4rl(file), str(file)))
    assert_same(dataset, back)


def test_format1_dataset_exports_what_it_has(tmp_path: Path) -> None:
    dataset = write(tmp_path / "d", [3, 2, 4], make_meta(rewards=False, end_reasons=False))
    assert dataset.missing_fields() == ["rewards", "end_reasons"]
    arrays = to_d4rl(dataset)
    assert "rewards" not in arrays and END_REASON_KEY not in arrays
    np.testing.assert_array_equal(arrays["timeouts"], [0, 0, 1, 0, 0, 1])  # every non-terminal end
    segments = from_d4rl(arrays, "test")
    assert [len(s.states) for s in segments] == [3, 2, 4] and segments[0].rewards is None
    assert [s.end_reason for s in segments] == [EndReason.TERMINATED, EndReason.TIME_OUT, EndReason.TIME_OUT]


def test_unmarked_jump_and_unflagged_end_split_segments() -> None:
    observations = np.arange(12, dtype=np.float32).reshape(4, 3)
    next_observations = observations + 3
    next_observations[1] = 100.0  # no flag, but the next observation is not this one's successor
    arrays = {
        "observations": observations,
        "actions": np.zeros((4, 2)),
        "next_observations": next_observations,
        "terminals": np.zeros(4, dtype=bool),
        "timeouts": np.zeros(4, dtype=bool),
    }
    segments = from_d4rl(arrays, "test")
    assert [len(s.states) for s in segments] == [3, 3]
    np.testing.assert_array_equal(segments[0].states[-1], [100.0] * 3)
    assert [s.end_reason for s in segments] == [EndReason.COLLECTION_END] * 2


def test_bad_d4rl_input_is_named(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match=r"test: missing key\(s\) \['next_observations'"):
        from_d4rl({"observations": np.zeros((2, 3)), "actions": np.zeros((2, 1))}, "test")
    arrays = {k: np.zeros((2, 3)) for k in ("observations", "next_observations")}
    arrays.update(actions=np.zeros((3, 1)), terminals=np.zeros(2), timeouts=np.zeros(2))
    with pytest.raises(DatasetError, match=r"one entry per transition \(2\)"):
        from_d4rl(arrays, "test")
    with pytest.raises(DatasetError, match=r"unknown file type '\.csv'"):
        save_d4rl({}, tmp_path / "x.csv")
    with pytest.raises(DatasetError, match="does not exist"):
        load_d4rl(tmp_path / "nope.npz")


def test_minari_round_trip_keeps_end_reasons_contacts_and_meta(tmp_path: Path) -> None:
    pytest.importorskip("minari")
    gymnasium = pytest.importorskip("gymnasium")
    from worldmodel.data.minari_io import META_KEY, read_minari, write_minari

    dataset = write(tmp_path / "d", [3, 2, 4, 5], make_meta(contact_dim=2))
    box = gymnasium.spaces.Box(-np.inf, np.inf, (STATE_DIM,), np.float32)
    actions = gymnasium.spaces.Box(-np.inf, np.inf, (ACTION_DIM,), np.float32)
    with pytest.warns(UserWarning):  # Minari asks for author, permalink etc.; not needed here
        write_minari(
            read_segments(dataset),
            "test/dummy-v0",
            root=tmp_path / "m",
            observation_space=box,
            action_space=actions,
            meta=dataset.meta,
        )
    segments, info = read_minari("test/dummy-v0", root=tmp_path / "m")
    assert info["episodes"] == 4 and info["steps"] == dataset.num_transitions and info["env_id"] is None
    assert DatasetMeta.from_dict(info[META_KEY], "metadata") == dataset.meta
    assert_same(dataset, write_segments(tmp_path / "back", dataset.meta, segments))
    with pytest.raises(DatasetError, match="not found locally"):
        read_minari("test/other-v0", root=tmp_path / "m")
