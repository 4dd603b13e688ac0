"""Tests of the on-disk trajectory dataset: round trips, appends, interrupted writers and clear errors."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from worldmodel.base.io import provenance
from worldmodel.data.dataset import TrajectoryDataset
from worldmodel.data.format import DatasetError, DatasetMeta, EndReason
from worldmodel.data.writer import DatasetWriter

STATE_DIM, ACTION_DIM = 5, 2


def make_meta(contact_dim: int = 0, has_termination: bool = False, state_dim: int = STATE_DIM) -> DatasetMeta:
    layout = {"position": (0, 2), "contact_forces": (2, state_dim)}
    return DatasetMeta(
        task="dummy",
        state_dim=state_dim,
        action_dim=ACTION_DIM,
        layout=layout,
        contact_dim=contact_dim,
        has_termination=has_termination,
        provenance=provenance({"seed": 0}, seed=0),
    )


def make_segment(length: int, seed: int, meta: DatasetMeta, shift: float = 0.0) -> dict[str, np.ndarray]:
    """A segment of ``length`` rows whose values are a function of ``seed`` (for checking what was read)."""
    rng = np.random.default_rng(seed)
    segment = {
        "states": rng.normal(shift, 1.0, (length, meta.state_dim)).astype(np.float32),
        "actions": rng.uniform(-1, 1, (length, meta.action_dim)).astype(np.float32),
    }
    if meta.has_termination:
        segment["terminated"] = np.zeros(length, dtype=bool)
        segment["terminated"][-1] = seed % 2 == 0
    if meta.contact_dim:
        segment["contacts"] = rng.integers(0, 2, (length, meta.contact_dim)).astype(np.float32)
    return segment


def write_dataset(
    path: Path, lengths: list[int], meta: DatasetMeta | None = None, shifts: list[float] | None = None
) -> list[dict[str, np.ndarray]]:
    """Writes segments of the given lengths; returns them (with the last action zeroed, as stored)."""
    meta = meta or make_meta()
    segments = [make_segment(n, i, meta, (shifts or [0.0] * len(lengths))[i]) for i, n in enumerate(lengths)]
    with DatasetWriter(path, meta) as writer:
        for segment in segments:
            writer.append_segment(**segment)
    for segment in segments:
        segment["actions"][-1] = 0.0
    return segments


def assert_segments_equal(dataset: TrajectoryDataset, segments: list[dict[str, np.ndarray]]) -> None:
    assert dataset.num_segments == len(segments)
    for i, expected in enumerate(segments):
        got = dataset.segment(i)
        assert set(got) == set(expected)
        for key, value in expected.items():
            np.testing.assert_array_equal(got[key], value, err_msg=f"segment {i} {key}")


def test_round_trip_with_aux_fields(tmp_path: Path) -> None:
    meta = make_meta(contact_dim=3, has_termination=True)
    segments = write_dataset(tmp_path / "d", [4, 7, 2], meta)
    dataset = TrajectoryDataset.open(tmp_path / "d")
    assert dataset.meta == meta
    assert_segments_equal(dataset, segments)
    assert dataset.complete
    assert isinstance(dataset.states, np.memmap) and not dataset.states.flags.writeable
    assert dataset.states.dtype == np.float32 and dataset.terminated.dtype == bool
    assert dataset.states.shape == (13, STATE_DIM) and dataset.contacts.shape == (13, 3)
    np.testing.assert_array_equal(dataset.segment_starts, [0, 4, 11])
    np.testing.assert_array_equal(dataset.segment_lengths, [4, 7, 2])
    assert (dataset.num_rows, dataset.num_transitions) == (13, 10)
    assert json.loads((tmp_path / "d" / "meta.json").read_text())["provenance"]["seed"] == 0
    summary = dataset.summary()
    assert summary["segments"] == 3 and summary["transitions"] == 10 and summary["rows"] == 13
    assert (summary["length_min"], summary["length_max"], summary["length_mean"]) == (2, 7, 13 / 3)
    assert summary["task"] == "dummy" and summary["state_dim"] == STATE_DIM and summary["windows"] == 0


def test_summary_counts_windows(tmp_path: Path) -> None:
    write_dataset(tmp_path / "d", [63, 64, 100, 128, 200])
    assert TrajectoryDataset.open(tmp_path / "d").summary()["windows"] == 0 + 1 + 2 + 3 + 5


def test_last_action_is_stored_as_zero(tmp_path: Path) -> None:
    meta = make_meta()
    segment = make_segment(3, 0, meta)
    with DatasetWriter(tmp_path / "d", meta) as writer:
        writer.append_segment(**segment)
    stored = TrajectoryDataset.open(tmp_path / "d").segment(0)["actions"]
    np.testing.assert_array_equal(stored[:2], segment["actions"][:2])
    np.testing.assert_array_equal(stored[2], 0.0)
    assert segment["actions"][2].any(), "the caller's array is not modified"


def test_empty_dataset_opens(tmp_path: Path) -> None:
    DatasetWriter(tmp_path / "d", make_meta()).close()
    dataset = TrajectoryDataset.open(tmp_path / "d")
    assert dataset.num_segments == 0 and dataset.states.shape == (0, STATE_DIM)
    assert dataset.summary()["length_max"] == 0


def test_append_mode_adds_segments_and_records_provenance(tmp_path: Path) -> None:
    first = write_dataset(tmp_path / "d", [5, 6])
    meta = make_meta()
    more = [make_segment(4, 10, meta), make_segment(3, 11, meta)]
    with DatasetWriter(tmp_path / "d", meta, mode="append") as writer:
        assert writer.num_segments == 2
        for segment in more:
            writer.append_segment(**segment)
    for segment in more:
        segment["actions"][-1] = 0.0
    dataset = TrajectoryDataset.open(tmp_path / "d")
    assert_segments_equal(dataset, first + more)
    assert len(dataset.meta.provenance["appends"]) == 1


def test_append_to_missing_folder_creates_it(tmp_path: Path) -> None:
    meta = make_meta()
    with DatasetWriter(tmp_path / "d", meta, mode="append") as writer:
        writer.append_segment(**make_segment(3, 0, meta))
    assert TrajectoryDataset.open(tmp_path / "d").num_segments == 1


def test_append_refuses_different_meta(tmp_path: Path) -> None:
    write_dataset(tmp_path / "d", [3])
    with pytest.raises(DatasetError, match=r"meta\.json.*cannot append.*contact_dim"):
        DatasetWriter(tmp_path / "d", make_meta(contact_dim=2), mode="append")


def test_new_refuses_existing_dataset(tmp_path: Path) -> None:
    write_dataset(tmp_path / "d", [3])
    with pytest.raises(DatasetError, match=r"already holds files.*mode='append'.*overwrite=True"):
        DatasetWriter(tmp_path / "d", make_meta())
    assert TrajectoryDataset.open(tmp_path / "d").num_segments == 1


def test_second_writer_on_same_folder_is_refused(tmp_path: Path) -> None:
    meta = make_meta()
    with DatasetWriter(tmp_path / "d", meta), pytest.raises(DatasetError, match="open in another DatasetWriter"):
        DatasetWriter(tmp_path / "d", meta, mode="append")


def test_overwrite_replaces_only_on_clean_close(tmp_path: Path) -> None:
    old = write_dataset(tmp_path / "d", [3, 4])
    meta = make_meta()
    with pytest.raises(RuntimeError), DatasetWriter(tmp_path / "d", meta, overwrite=True) as writer:
        writer.append_segment(**make_segment(9, 5, meta))
        raise RuntimeError("collection failed")
    assert_segments_equal(TrajectoryDataset.open(tmp_path / "d"), old)
    with DatasetWriter(tmp_path / "d", meta, overwrite=True) as writer:
        writer.append_segment(**make_segment(9, 5, meta))
        assert TrajectoryDataset.open(tmp_path / "d").num_segments == 2, "old data readable until close"
    dataset = TrajectoryDataset.open(tmp_path / "d")
    assert dataset.num_segments == 1 and dataset.num_rows == 9
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d"]


def test_overwrite_refuses_a_folder_that_is_not_a_dataset(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("keep me")
    with pytest.raises(DatasetError, match=r"holds files but is not a dataset \(no meta\.json\)"):
        DatasetWriter(tmp_path, make_meta(), overwrite=True)
    assert (tmp_path / "notes.txt").read_text() == "keep me"


def test_interrupted_writer_keeps_flushed_segments(tmp_path: Path) -> None:
    """A writer dropped without close, with an unflushed segment and a torn tail: flushed segments survive."""
    meta = make_meta(has_termination=True)
    segments = [make_segment(n, i, meta) for i, n in enumerate([5, 6, 7])]
    writer = DatasetWriter(tmp_path / "d", meta, flush_every=0)
    writer.append_segment(**segments[0])
    writer.append_segment(**segments[1])
    writer.flush()
    writer.append_segment(**segments[2])
    writer._files["states"].write(b"\x01\x02\x03")  # a torn write: not a whole row
    del writer  # no close: Python flushes the buffers, but the index is never rewritten
    for segment in segments:
        segment["actions"][-1] = 0.0
    dataset = TrajectoryDataset.open(tmp_path / "d")
    assert not dataset.complete
    assert_segments_equal(dataset, segments[:2])
    with DatasetWriter(tmp_path / "d", meta, mode="append") as writer:
        writer.append_segment(**make_segment(7, 2, meta))
    dataset = TrajectoryDataset.open(tmp_path / "d")
    assert dataset.complete
    assert_segments_equal(dataset, segments)
    assert (tmp_path / "d" / "states.f32").stat().st_size == 18 * STATE_DIM * 4


_KILLED_WRITER = """
import sys, numpy as np
sys.path.insert(0, {root!r})
from tests.worldmodel.test_dataset import make_meta, make_segment
from worldmodel.data.writer import DatasetWriter
meta = make_meta(contact_dim=2)
writer = DatasetWriter({path!r}, meta, flush_every=0)
for i in range(100000):
    writer.append_segment(**make_segment(50 + i % 7, i, meta))
    if i % 2:
        writer.flush()
        print(i + 1, flush=True)
"""


def test_writer_killed_with_sigkill_leaves_committed_segments(tmp_path: Path) -> None:
    root = str(Path(__file__).resolve().parents[2])
    script = textwrap.dedent(_KILLED_WRITER).format(root=root, path=str(tmp_path / "d"))
    child = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        for line in child.stdout:
            if int(line) >= 6:
                break
        os.kill(child.pid, signal.SIGKILL)
    finally:
        child.wait(timeout=30)
    assert child.returncode == -signal.SIGKILL
    dataset = TrajectoryDataset.open(tmp_path / "d")
    assert dataset.num_segments >= 6 and not dataset.complete
    meta = make_meta(contact_dim=2)
    expected = [make_segment(50 + i % 7, i, meta) for i in range(dataset.num_segments)]
    for segment in expected:
        segment["actions"][-1] = 0.0
    assert_segments_equal(dataset, expected)
    with DatasetWriter(tmp_path / "d", meta, mode="append") as writer:
        writer.append_segment(**make_segment(3, 0, meta))
    assert TrajectoryDataset.open(tmp_path / "d").num_segments == len(expected) + 1


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"states": np.zeros((4, STATE_DIM + 1))}, r"states should have shape \(L, 5\).*state_dim=5.*\(4, 6\)"),
        ({"actions": np.zeros((3, ACTION_DIM))}, r"actions should have shape \(4, 2\).*got \(3, 2\)"),
        ({"states": np.full((4, STATE_DIM), np.nan)}, r"states has a non-finite value nan at row 0"),
        ({"actions": np.array([[0, 0], [0, np.inf], [0, 0], [0, 0]])}, r"actions .*non-finite .*row 1, dim 1"),
        ({"states": np.zeros((1, STATE_DIM)), "actions": np.zeros((1, ACTION_DIM))}, r"at least 2 rows"),
        ({"terminated": None}, r"terminated is required"),
        ({"terminated": np.array([0, 1, 0, 0], dtype=bool)}, r"terminated is True at row 1 before the last"),
        ({"terminated": np.array([0, 0, 0, 2])}, r"terminated should be \(4,\) bool"),
        ({"contacts": np.zeros((4, 2))}, r"contacts was given but the dataset meta does not declare it"),
        ({"states": np.array([["a"] * STATE_DIM] * 4)}, r"states should be real numbers"),
    ],
)
def test_append_segment_rejects_bad_input(tmp_path: Path, change: dict, match: str) -> None:
    meta = make_meta(has_termination=True)
    segment = {**make_segment(4, 0, meta), **change}
    with DatasetWriter(tmp_path / "d", meta) as writer:
        with pytest.raises(DatasetError, match=match):
            writer.append_segment(**segment)
        writer.append_segment(**make_segment(4, 0, meta))
    assert TrajectoryDataset.open(tmp_path / "d").num_rows == 4, "a rejected segment writes nothing"


def _corrupt(folder: Path, name: str, data: bytes | None = None, size: int | None = None) -> None:
    file = folder / name
    if data is not None:
        file.write_bytes(data)
    elif size is not None:
        os.truncate(file, size)
    else:
        file.unlink()


@pytest.mark.parametrize(
    ("damage", "match"),
    [
        (lambda d: _corrupt(d, "meta.json"), r"meta\.json is missing"),
        (lambda d: _corrupt(d, "meta.json", b"{not json"), r"meta\.json is not valid JSON"),
        (
            lambda d: _corrupt(d, "meta.json", b'{"task": "x", "state_dim": 5}'),
            r"meta\.json: missing field\(s\) \['action_dim', 'layout'\]",
        ),
        (
            lambda d: _edit_json(d / "meta.json", state_dim="5"),
            r"meta\.json: field 'state_dim' should be an int >= 1, got '5'",
        ),
        (
            lambda d: _edit_json(d / "meta.json", layout={"a": [0, 9]}),
            r"meta\.json: field 'layout' entry 'a' = \(0, 9\).*state_dim=5",
        ),
        (lambda d: _corrupt(d, "index.json"), r"index\.json is missing"),
        (lambda d: _corrupt(d, "index.json", b"[1, 2"), r"index\.json is not valid JSON"),
        (lambda d: _edit_json(d / "index.json", num_rows=-1), r"index\.json: field 'num_rows' should be a non-neg"),
        (lambda d: _edit_json(d / "index.json", num_rows=99), r"index\.json: field 'num_rows' is 99 but .* sum to 10"),
        (lambda d: _corrupt(d, "actions.f32"), r"actions\.f32 is missing"),
        (lambda d: _corrupt(d, "terminated.u8"), r"terminated\.u8 is missing"),
        (lambda d: _corrupt(d, "states.f32", size=100), r"states\.f32 is truncated: 100 bytes.*10 rows x 5 x 4"),
        (lambda d: _corrupt(d, "segment_lengths.i64", size=8), r"segment_lengths\.i64 is truncated"),
        (lambda d: _append(d / "actions.f32", 8 * 3), r"actions\.f32 holds 13 rows but index\.json commits 10"),
        (lambda d: _append(d / "states.f32", 4), r"states\.f32: 204 bytes is not a multiple of the row size 20"),
        (lambda d: _edit_json(d / "meta.json", state_dim=4, layout={}), r"states\.f32: 200 bytes .*row size 16"),
        (
            lambda d: _poke(d / "states.f32", 7 * 5 + 3, np.float32(np.nan)),
            r"states\.f32: non-finite value nan at "
            r"row 7 \(segment 1, step 3\), dim contact_forces\[1\]",
        ),
        (lambda d: _poke(d / "terminated.u8", 2, np.uint8(1)), r"terminated\.u8: value 1 at row 2 .*only on the last"),
        (lambda d: _poke(d / "terminated.u8", 3, np.uint8(7)), r"terminated\.u8: value 7 at row 3"),
    ],
)
def test_open_rejects_damaged_dataset(tmp_path: Path, damage, match: str) -> None:
    folder = tmp_path / "d"
    write_dataset(folder, [4, 6], make_meta(has_termination=True))
    damage(folder)
    with pytest.raises(DatasetError, match=match):
        TrajectoryDataset.open(folder)


def test_verify_false_skips_the_value_scan(tmp_path: Path) -> None:
    write_dataset(tmp_path / "d", [4, 6])
    _poke(tmp_path / "d" / "states.f32", 0, np.float32(np.inf))
    dataset = TrajectoryDataset.open(tmp_path / "d", verify=False)
    assert np.isinf(dataset.states[0, 0])
    with pytest.raises(DatasetError, match=r"states\.f32: non-finite value inf at row 0 \(segment 0, step 0\)"):
        dataset.verify()


def test_open_missing_folder(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match=r"dataset folder .*nowhere does not exist"):
        TrajectoryDataset.open(tmp_path / "nowhere")


def test_segment_index_out_of_range(tmp_path: Path) -> None:
    write_dataset(tmp_path / "d", [3])
    with pytest.raises(IndexError, match="segment 1 is out of range"):
        TrajectoryDataset.open(tmp_path / "d").segment(1)


def test_meta_names_dims_by_layout() -> None:
    meta = make_meta()
    assert meta.state_dim_name(3) == "contact_forces[1]" and meta.state_dim_name(0) == "position[0]"
    assert DatasetMeta("t", 3, 1, {"a": (0, 1)}).state_dim_name(2) == "state[2]"


def _edit_json(file: Path, **changes: object) -> None:
    file.write_text(json.dumps({**json.loads(file.read_text()), **changes}))


def _append(file: Path, num_bytes: int) -> None:
    with file.open("ab") as handle:
        handle.write(b"\0" * num_bytes)


def _poke(file: Path, offset: int, value: np.generic) -> None:
    with file.open("r+b") as handle:
        handle.seek(offset * value.itemsize)
        handle.write(value.tobytes())


def _meta_with_rewards() -> DatasetMeta:
    return dataclasses.replace(make_meta(has_termination=True), has_rewards=True, has_end_reasons=True)


def test_rewards_and_end_reasons_round_trip(tmp_path: Path) -> None:
    meta = _meta_with_rewards()
    with DatasetWriter(tmp_path / "d", meta) as writer:
        writer.append_segment(**make_segment(3, 0, meta), rewards=[1.0, 2.0, 9.0], end_reason=EndReason.TERMINATED)
        writer.append_segment(**make_segment(2, 1, meta), rewards=[3.0, 9.0], end_reason=EndReason.SEGMENT_CAP)
    dataset = TrajectoryDataset.open(tmp_path / "d")
    np.testing.assert_array_equal(dataset.rewards, [1.0, 2.0, 0.0, 3.0, 0.0])  # last entries are padding
    np.testing.assert_array_equal(dataset.segment_end_reasons, [EndReason.TERMINATED, EndReason.SEGMENT_CAP])
    assert dataset.missing_fields() == [] and dataset.summary()["end_reasons"]["segment_cap"] == 1
    assert set(dataset.segment(0)) == {"states", "actions", "terminated", "rewards"}


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"rewards": None}, r"rewards is required"),
        ({"rewards": [1.0, 2.0]}, r"rewards should have shape \(4,\), got \(2,\)"),
        ({"rewards": [0.0, np.nan, 0.0, 0.0]}, r"rewards has a non-finite value nan at row 1"),
        ({"end_reason": 7}, r"end_reason should be an EndReason \[1, 2, 3, 4\], got 7"),
        ({"end_reason": EndReason.TIME_OUT, "terminal": True}, r"end_reason TIME_OUT disagrees with terminated"),
    ],
)
def test_bad_rewards_and_end_reasons_are_refused(tmp_path: Path, change: dict, match: str) -> None:
    meta = _meta_with_rewards()
    segment = {**make_segment(4, 1, meta), "rewards": np.zeros(4), "end_reason": EndReason.TIME_OUT}
    if change.pop("terminal", False):
        segment["terminated"] = np.array([0, 0, 0, 1], dtype=bool)
    with DatasetWriter(tmp_path / "d", meta) as writer, pytest.raises(DatasetError, match=match):
        writer.append_segment(**{**segment, **change})


def test_a_format1_dataset_opens_without_the_new_columns(tmp_path: Path) -> None:
    segments = write_dataset(tmp_path / "d", [3, 4], make_meta(has_termination=True))
    _edit_json(tmp_path / "d" / "index.json", format_version=1)
    meta = json.loads((tmp_path / "d" / "meta.json").read_text())
    del meta["has_rewards"], meta["has_end_reasons"]
    (tmp_path / "d" / "meta.json").write_text(json.dumps(meta))
    dataset = TrajectoryDataset.open(tmp_path / "d")
    assert_segments_equal(dataset, segments)
    assert dataset.rewards is None and dataset.segment_end_reasons is None
    assert dataset.missing_fields() == ["rewards", "end_reasons"]
    _edit_json(tmp_path / "d" / "index.json", format_version=3)
    with pytest.raises(DatasetError, match=r"'format_version' is 3; this code reads \[1, 2\]"):
        TrajectoryDataset.open(tmp_path / "d")


def test_end_reason_that_disagrees_with_the_termination_flag_is_found_on_open(tmp_path: Path) -> None:
    meta = _meta_with_rewards()
    with DatasetWriter(tmp_path / "d", meta) as writer:
        writer.append_segment(**make_segment(3, 1, meta), rewards=np.zeros(3), end_reason=EndReason.TIME_OUT)
    _poke(tmp_path / "d" / "segment_end.u8", 0, np.uint8(EndReason.TERMINATED))
    with pytest.raises(DatasetError, match=r"segment 0 ends TERMINATED but its last row has terminated=False"):
        TrajectoryDataset.open(tmp_path / "d")


@pytest.mark.parametrize("state", ["between_renames", "closed_not_swapped", "swapped_not_cleaned"])
def test_an_overwrite_cut_short_is_finished_by_the_next_writer(tmp_path: Path, state: str) -> None:
    """The states a crash can leave inside close()'s swap, built on disk; no copy may be lost."""
    write_dataset(tmp_path / "d", [3, 4])  # replaced: a complete newer copy had been committed
    new = write_dataset(tmp_path / ".d.partial", [5], shifts=[7.0])  # a closed staging folder
    if state == "between_renames":
        os.replace(tmp_path / "d", tmp_path / ".d.replaced")
    elif state == "swapped_not_cleaned":
        os.replace(tmp_path / "d", tmp_path / ".d.replaced")
        os.replace(tmp_path / ".d.partial", tmp_path / "d")
    with DatasetWriter(tmp_path / "d", make_meta(), mode="append") as writer:
        assert writer.num_segments == 1, "the newer, complete copy is the one in place"
    assert_segments_equal(TrajectoryDataset.open(tmp_path / "d"), new)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d"]


def test_an_unfinished_overwrite_is_discarded_and_the_old_dataset_kept(tmp_path: Path) -> None:
    old = write_dataset(tmp_path / "d", [3, 4])
    meta = make_meta()
    writer = DatasetWriter(tmp_path / "d", meta, overwrite=True)
    writer.append_segment(**make_segment(5, 9, meta))
    writer.flush()
    del writer  # dropped without close: the staging folder is not closed
    assert_segments_equal(TrajectoryDataset.open(tmp_path / "d"), old)
    with DatasetWriter(tmp_path / "d", meta, overwrite=True):
        assert not (tmp_path / ".d.partial" / "states.f32").stat().st_size, "the unfinished staging was cleared"
    assert TrajectoryDataset.open(tmp_path / "d").num_segments == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d"]
