"""Tests of the split, windows, normalizer and batches built from a trajectory dataset."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from tests.worldmodel.test_dataset import make_meta, make_segment, write_dataset
from worldmodel.base.config import from_dict
from worldmodel.base.errors import ConfigError
from worldmodel.data.dataset import TrajectoryDataset
from worldmodel.data.format import DatasetError
from worldmodel.data.normalizer import Normalizer
from worldmodel.data.windows import (
    DataConfig,
    DeviceArrays,
    WindowData,
    load_splits,
    split_segments,
    window_starts,
)
from worldmodel.data.writer import DatasetWriter

LENGTHS = [63, 64, 100, 128, 200]
# segment starts 0, 63, 127, 227, 355; windows of 64 at stride 32 while start + 64 <= L:
# 63 -> none; 64 -> 0; 100 -> 0, 32; 128 -> 0, 32, 64; 200 -> 0, 32, 64, 96, 128
EXPECTED_STARTS = [63, 127, 159, 227, 259, 291, 355, 387, 419, 451, 483]


def test_window_starts_by_hand() -> None:
    starts = np.cumsum([0, *LENGTHS[:-1]])
    got = window_starts(starts, np.array(LENGTHS), np.arange(5), window=64, stride=32)
    assert got.dtype == np.int64
    np.testing.assert_array_equal(got, EXPECTED_STARTS)
    np.testing.assert_array_equal(
        window_starts(starts, np.array(LENGTHS), np.array([3, 1]), 64, 32), [227, 259, 291, 63]
    )
    np.testing.assert_array_equal(window_starts(starts, np.array(LENGTHS), np.array([4]), 100, 100), [355, 455])
    assert window_starts(starts, np.array(LENGTHS), np.array([0]), 64, 32).size == 0


def test_windows_never_cross_a_segment(tmp_path: Path) -> None:
    write_dataset(tmp_path / "d", LENGTHS)
    dataset = TrajectoryDataset.open(tmp_path / "d")
    normalizer = Normalizer.fit(dataset, np.arange(5))
    windows = WindowData(dataset, np.arange(5), normalizer, 32, 32, 32, "cpu")
    np.testing.assert_array_equal(windows.starts, EXPECTED_STARTS)
    segment = np.searchsorted(dataset.segment_starts, windows.starts, side="right") - 1
    ends = dataset.segment_starts[segment] + dataset.segment_lengths[segment]
    assert (windows.starts + 64 <= ends).all()


@pytest.mark.parametrize(("num_segments", "num_val"), [(2, 1), (5, 1), (10, 1), (31250, 3125), (101, 10)])
def test_split_sizes_disjoint_and_deterministic(num_segments: int, num_val: int) -> None:
    train, val = split_segments(num_segments, 0.1, seed=3)
    assert val.size == num_val and train.size == num_segments - num_val
    assert not set(train) & set(val)
    np.testing.assert_array_equal(np.sort(np.concatenate([train, val])), np.arange(num_segments))
    again = split_segments(num_segments, 0.1, seed=3)
    np.testing.assert_array_equal(again[0], train)
    np.testing.assert_array_equal(again[1], val)


def test_split_depends_on_seed_and_needs_two_segments() -> None:
    assert not np.array_equal(split_segments(1000, 0.1, 0)[1], split_segments(1000, 0.1, 1)[1])
    with pytest.raises(DatasetError, match="at least 2 segments, the dataset has 1"):
        split_segments(1, 0.1, 0)


def test_normalizer_is_fitted_on_train_segments_only(tmp_path: Path) -> None:
    """Validation segments are shifted by +100; their mean must not leak into the statistics."""
    write_dataset(tmp_path / "d", [70, 80, 90, 75], shifts=[0.0, 100.0, 0.0, 100.0])
    dataset = TrajectoryDataset.open(tmp_path / "d")
    train = np.array([0, 2])
    normalizer = Normalizer.fit(dataset, train, chunk_rows=17)
    states = np.concatenate([dataset.segment(i)["states"] for i in train]).astype(np.float64)
    actions = np.concatenate([dataset.segment(i)["actions"][:-1] for i in train]).astype(np.float64)
    np.testing.assert_allclose(normalizer.state_mean.numpy(), states.mean(0), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(normalizer.state_std.numpy(), states.std(0), rtol=1e-5)
    np.testing.assert_allclose(normalizer.action_mean.numpy(), actions.mean(0), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(normalizer.action_std.numpy(), actions.std(0), rtol=1e-5)
    assert (normalizer.state_mean.abs() < 1).all(), "the +100 validation shift is not used"
    one_chunk = Normalizer.fit(dataset, train, chunk_rows=10**6)
    torch.testing.assert_close(one_chunk.state_mean, normalizer.state_mean)
    torch.testing.assert_close(one_chunk.state_std, normalizer.state_std)


def _constant_dims_dataset(path: Path) -> TrajectoryDataset:
    meta = make_meta()
    with DatasetWriter(path, meta) as writer:
        for i in range(3):
            segment = make_segment(70, i, meta)
            segment["states"][:, 3] = 0.0  # contact_forces[1]
            segment["states"][:, 4] = 2.5  # contact_forces[2]
            writer.append_segment(**segment)
    return TrajectoryDataset.open(path)


def test_constant_dims_error_names_them(tmp_path: Path) -> None:
    dataset = _constant_dims_dataset(tmp_path / "d")
    with pytest.raises(
        DatasetError, match=r"contact_forces\[1\], contact_forces\[2\].*data\.constant_dims=passthrough"
    ):
        Normalizer.fit(dataset, np.arange(3), "error")


def test_constant_dims_passthrough_uses_unit_std(tmp_path: Path) -> None:
    dataset = _constant_dims_dataset(tmp_path / "d")
    normalizer = Normalizer.fit(dataset, np.arange(3), "passthrough")
    assert normalizer.constant_state_dims == [3, 4] and normalizer.constant_action_dims == []
    assert normalizer.state_std[3] == 1.0 and normalizer.state_std[4] == 1.0
    normalized = normalizer.normalize_states(torch.from_numpy(np.array(dataset.states[:10])))
    assert torch.isfinite(normalized).all() and (normalized[:, 3:] == 0).all()


def test_normalizer_round_trip_and_state_dict(tmp_path: Path) -> None:
    write_dataset(tmp_path / "d", [70, 70])
    normalizer = Normalizer.fit(TrajectoryDataset.open(tmp_path / "d"), np.arange(2))
    x = torch.randn(3, 4, 5)
    a = torch.randn(7, 2)
    torch.testing.assert_close(normalizer.denormalize_states(normalizer.normalize_states(x)), x)
    torch.testing.assert_close(normalizer.denormalize_actions(normalizer.normalize_actions(a)), a)
    restored = Normalizer.from_state_dict(normalizer.state_dict())
    torch.testing.assert_close(restored.normalize_states(x), normalizer.normalize_states(x))
    with pytest.raises(ValueError, match=r"states should have shape \(\.\.\., 5\), got \(3, 4\)"):
        normalizer.normalize_states(torch.zeros(3, 4))
    with pytest.raises(ValueError, match=r"missing keys \['state_std'\]"):
        Normalizer.from_state_dict({k: v for k, v in normalizer.state_dict().items() if k != "state_std"})


@pytest.fixture
def aux_dataset(tmp_path: Path) -> TrajectoryDataset:
    write_dataset(tmp_path / "d", LENGTHS, make_meta(contact_dim=3, has_termination=True))
    return TrajectoryDataset.open(tmp_path / "d")


@pytest.mark.parametrize("cached", [False, True])
def test_batch_gathers_normalized_windows(aux_dataset: TrajectoryDataset, cached: bool) -> None:
    dataset = aux_dataset
    normalizer = Normalizer.fit(dataset, np.arange(5))
    cache = DeviceArrays(dataset, normalizer, torch.device("cpu"), chunk_rows=50) if cached else None
    windows = WindowData(dataset, np.arange(5), normalizer, 32, 32, 32, "cpu", cache=cache)
    ids = np.array([10, 0, 3])
    batch = windows.batch(ids)
    assert batch.states.shape == (3, 64, 5) and batch.actions.shape == (3, 64, 2)
    assert batch.terminated.shape == (3, 64) and batch.terminated.dtype == torch.bool
    assert batch.contacts.shape == (3, 64, 3) and batch.states.dtype == torch.float32
    rows = np.array(EXPECTED_STARTS)[ids][:, None] + np.arange(64)
    expected = (torch.from_numpy(dataset.states[rows]) - normalizer.state_mean) / normalizer.state_std
    torch.testing.assert_close(batch.states, expected)
    torch.testing.assert_close(batch.contacts, torch.from_numpy(dataset.contacts[rows]))
    torch.testing.assert_close(batch.terminated, torch.from_numpy(dataset.terminated[rows]))
    torch.testing.assert_close(windows.batch(torch.from_numpy(ids)).states, batch.states)
    np.testing.assert_array_equal(batch.index.numpy(), ids)
    with pytest.raises(IndexError, match=r"outside \[0, 11\)"):
        windows.batch(np.array([11]))


def test_rows_and_long_horizon_starts(aux_dataset: TrajectoryDataset) -> None:
    normalizer = Normalizer.fit(aux_dataset, np.arange(5))
    windows = WindowData(aux_dataset, np.array([2, 4]), normalizer, 32, 32, 32, "cpu")
    np.testing.assert_array_equal(windows.long_horizon_starts(32, 128), [355])
    np.testing.assert_array_equal(windows.long_horizon_starts(32, 16), [127, 175, 355, 403, 451, 499])
    batch = windows.rows(np.array([355, 127]), 100)
    assert batch.states.shape == (2, 100, 5) and batch.index.tolist() == [355, 127]
    assert batch.terminated[1, -1] and batch.terminated.sum() == 1, "segment 2 (seed 2) ends terminated"
    with pytest.raises(ValueError, match=r"span \[500, 660\) is not inside one segment .*ends at row 555"):
        windows.rows(np.array([500]), 160)
    with pytest.raises(ValueError, match=r"segment 0 .*in split: False"):
        windows.rows(np.array([0]), 10)


def test_window_data_without_long_segments_says_what_is_needed(tmp_path: Path) -> None:
    write_dataset(tmp_path / "d", [40, 63, 20])
    dataset = TrajectoryDataset.open(tmp_path / "d")
    with pytest.raises(DatasetError, match=r"no window of 64 rows.*longest has 63 rows.*at least 64 rows"):
        WindowData(dataset, np.arange(3), Normalizer.fit(dataset, np.arange(3)), 32, 32, 32, "cpu")


def test_load_splits_end_to_end(tmp_path: Path) -> None:
    write_dataset(tmp_path / "d", [100 + 10 * i for i in range(20)])
    config = DataConfig(path=str(tmp_path / "d"), val_fraction=0.1, split_seed=1)
    dataset, normalizer, train, val = load_splits(config, "cpu")
    assert dataset.num_segments == 20
    assert len(train.segment_ids) == 18 and len(val.segment_ids) == 2
    assert not set(train.segment_ids) & set(val.segment_ids)
    fitted = Normalizer.fit(dataset, train.segment_ids)
    torch.testing.assert_close(normalizer.state_mean, fitted.state_mean)
    assert val.normalizer.state_mean.equal(normalizer.state_mean), "validation uses the training statistics"
    assert train.num_windows + val.num_windows == dataset.summary()["windows"]
    cached = load_splits(DataConfig(path=str(tmp_path / "d"), split_seed=1, device_cache=True), "cpu")
    assert cached[2].cache is cached[3].cache is not None
    torch.testing.assert_close(
        cached[3].batch(np.arange(val.num_windows)).states, val.batch(np.arange(val.num_windows)).states
    )


def test_load_splits_errors(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match=r"data\.path is empty"):
        load_splits(DataConfig(), "cpu")
    write_dataset(tmp_path / "short", [40, 50, 30])
    with pytest.raises(
        DatasetError, match=r"training split: .*no window of 64 rows.*longest has \d+ rows.*at least 64"
    ):
        load_splits(DataConfig(path=str(tmp_path / "short"), split_seed=0), "cpu")
    with pytest.raises(DatasetError, match=r"missing.*does not exist"):
        load_splits(DataConfig(path=str(tmp_path / "missing")), "cpu")


def test_data_config_is_validated() -> None:
    assert DataConfig().window == 64
    with pytest.raises(ConfigError, match=r"data\.val_fraction must be a finite number in \(0, 1\), got 1.5"):
        DataConfig(val_fraction=1.5)
    with pytest.raises(ConfigError, match=r"constant_dims.*'error', 'passthrough'"):
        from_dict(DataConfig, {"constant_dims": "ignore"}, "data")
    with pytest.raises(ConfigError, match=r"data\.stride must be an integer >= 1, got 0"):
        from_dict(DataConfig, {"stride": 0}, "data")
