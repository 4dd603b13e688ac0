"""A dataset in the field's flat transition format (D4RL's dict), as ``.npz`` or HDF5, and back.

The D4RL-style dict holds one entry per transition (N_t = rows - segments):

=====================  ==============  =================================================================
key                    shape, dtype    meaning
=====================  ==============  =================================================================
``observations``       (N_t, D) f32    state s_t
``actions``            (N_t, A) f32    action a_t
``rewards``            (N_t,) f32      simulator reward r_t (left out where the dataset stores none)
``next_observations``  (N_t, D) f32    state s_{t+1}
``terminals``          (N_t,) bool     s_{t+1} is terminal
``timeouts``           (N_t,) bool     the segment ends at s_{t+1} without termination (time-out, cut at the
                                       segment cap, or end of collection)
``infos/end_reason``   (N_t,) u8       :class:`~worldmodel.data.format.EndReason` at a segment's last transition,
                                       0 elsewhere (only where the dataset stores end reasons)
``metadata/worldmodel_meta``  ()  str  the source ``meta.json`` as JSON text
=====================  ==============  =================================================================

Segments are the runs between ``terminals | timeouts``; reading also splits where ``next_observations[t]`` is not
``observations[t + 1]`` (a file that marks no boundary there), and the last transition ends a segment. HDF5 needs
``h5py`` (Minari's ``hdf5`` extra brings it); ``.npz`` needs nothing beyond NumPy.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from worldmodel.data.dataset import TrajectoryDataset
from worldmodel.data.format import DatasetError, DatasetMeta, EndReason
from worldmodel.data.writer import DatasetWriter

D4RL_KEYS = ("observations", "actions", "rewards", "next_observations", "terminals", "timeouts")
END_REASON_KEY = "infos/end_reason"
META_KEY = "metadata/worldmodel_meta"


@dataclasses.dataclass(frozen=True)
class Segment:
    """One segment in memory, the unit every interchange format reads and writes.

    Attributes:
        states: (L, D) float32.
        actions: (L, A) float32; the last row is padding.
        rewards: (L,) float32 (last entry padding), or None where the source has no rewards.
        end_reason: Why the segment ends.
        contacts: (L, C) float32, or None where the source has none (D4RL-style files never carry them).
    """

    states: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray | None
    end_reason: EndReason
    contacts: np.ndarray | None = None


def read_segments(dataset: TrajectoryDataset) -> Iterator[Segment]:
    """The dataset's segments in storage order; an end reason is inferred where none is stored (TERMINATED from the
    termination flag, else TIME_OUT)."""
    for i in range(dataset.num_segments):
        rows = dataset.segment(i)
        if dataset.segment_end_reasons is not None:
            reason = EndReason(int(dataset.segment_end_reasons[i]))
        else:
            terminal = "terminated" in rows and bool(rows["terminated"][-1])
            reason = EndReason.TERMINATED if terminal else EndReason.TIME_OUT
        states, actions = np.asarray(rows["states"]), np.asarray(rows["actions"])
        yield Segment(states, actions, _get(rows, "rewards"), reason, _get(rows, "contacts"))


def _get(rows: dict[str, np.ndarray], key: str) -> np.ndarray | None:
    return np.asarray(rows[key]) if key in rows else None


def write_segments(path: str | Path, meta: DatasetMeta, segments: Iterable[Segment]) -> TrajectoryDataset:
    """Writes ``segments`` as a new dataset at ``path`` (refuses an existing one) and opens it.

    ``meta.has_rewards`` must say whether the segments carry rewards and ``meta.contact_dim`` how wide their contacts
    are (0: none); termination flags are written from the end reasons where ``meta.has_termination``; end reasons
    where ``meta.has_end_reasons``.

    Raises:
        DatasetError: On a segment that does not fit ``meta`` (named by its index), or an existing dataset.
    """
    with DatasetWriter(path, meta, mode="new", flush_every=0) as writer:
        for index, segment in enumerate(segments):
            flags = None
            if meta.has_termination:
                flags = np.zeros(len(segment.states), dtype=bool)
                flags[-1] = segment.end_reason == EndReason.TERMINATED
            elif segment.end_reason == EndReason.TERMINATED:
                raise DatasetError(
                    f"segment {index} ends by termination but task {meta.task!r} has no termination; "
                    "import it as a task that terminates"
                )
            try:
                writer.append_segment(
                    segment.states,
                    segment.actions,
                    terminated=flags,
                    contacts=segment.contacts if meta.contact_dim else None,
                    rewards=segment.rewards if meta.has_rewards else None,
                    end_reason=segment.end_reason if meta.has_end_reasons else None,
                )
            except DatasetError as error:
                raise DatasetError(f"segment {index}: {error}") from error
    return TrajectoryDataset.open(path)


def to_d4rl(dataset: TrajectoryDataset) -> dict[str, np.ndarray]:
    """The D4RL-style dict of the module docstring (``rewards`` and ``infos/end_reason`` only where stored)."""
    lengths, starts = dataset.segment_lengths, dataset.segment_starts
    last_row = np.zeros(dataset.num_rows, dtype=bool)
    last_row[starts + lengths - 1] = True
    rows = np.flatnonzero(~last_row)
    ends = np.cumsum(lengths - 1) - 1  # index of each segment's last transition
    reasons = np.array([segment.end_reason for segment in _reasons_only(dataset)], dtype=np.uint8)
    terminals = np.zeros(rows.size, dtype=bool)
    terminals[ends] = reasons == EndReason.TERMINATED
    timeouts = np.zeros(rows.size, dtype=bool)
    timeouts[ends] = reasons != EndReason.TERMINATED
    arrays = {
        "observations": np.asarray(dataset.states[rows]),
        "actions": np.asarray(dataset.actions[rows]),
        "next_observations": np.asarray(dataset.states[rows + 1]),
        "terminals": terminals,
        "timeouts": timeouts,
        META_KEY: np.array(json.dumps(dataset.meta.to_dict(), default=str)),
    }
    if dataset.rewards is not None:
        arrays["rewards"] = np.asarray(dataset.rewards[rows])
    if dataset.segment_end_reasons is not None:
        end_reason = np.zeros(rows.size, dtype=np.uint8)
        end_reason[ends] = reasons
        arrays[END_REASON_KEY] = end_reason
    return arrays


def _reasons_only(dataset: TrajectoryDataset) -> Iterator[Segment]:
    """:func:`read_segments` without touching the big columns when end reasons are stored."""
    if dataset.segment_end_reasons is not None:
        empty = np.zeros((0, 0), dtype=np.float32)
        yield from (Segment(empty, empty, None, EndReason(int(r))) for r in dataset.segment_end_reasons)
    else:
        yield from read_segments(dataset)


def from_d4rl(arrays: dict[str, np.ndarray], where: str) -> list[Segment]:
    """Cuts a D4RL-style dict into segments (module docstring); ``where`` names the source in errors.

    Raises:
        DatasetError: On a missing key or arrays whose lengths disagree.
    """
    missing = [key for key in D4RL_KEYS if key != "rewards" and key not in arrays]
    if missing:
        raise DatasetError(f"{where}: missing key(s) {missing}; a D4RL-style dataset needs {list(D4RL_KEYS)}")
    observations, next_observations = np.asarray(arrays["observations"]), np.asarray(arrays["next_observations"])
    count = len(observations)
    present = [key for key in (*D4RL_KEYS, END_REASON_KEY) if key in arrays]
    wrong = {key: np.shape(arrays[key]) for key in present if np.shape(arrays[key])[:1] != (count,)}
    if wrong or observations.ndim != 2 or next_observations.shape != observations.shape:
        shapes = {key: np.shape(arrays[key]) for key in present}
        raise DatasetError(f"{where}: every key needs one entry per transition ({count}), got shapes {shapes}")
    terminals = np.asarray(arrays["terminals"], dtype=bool)
    timeouts = np.asarray(arrays["timeouts"], dtype=bool)
    jumps = np.zeros(count, dtype=bool)
    jumps[:-1] = (next_observations[:-1] != observations[1:]).any(axis=1)
    boundary = terminals | timeouts | jumps
    boundary[-1:] = True
    ends = np.flatnonzero(boundary)
    starts = np.concatenate([[0], ends[:-1] + 1])
    codes = np.asarray(arrays.get(END_REASON_KEY, np.zeros(count)), dtype=np.int64)
    rewards = np.asarray(arrays["rewards"], dtype=np.float32) if "rewards" in arrays else None
    actions = np.asarray(arrays["actions"], dtype=np.float32)
    segments = []
    for start, end in zip(starts.tolist(), ends.tolist(), strict=True):
        if codes[end]:
            reason = EndReason(int(codes[end]))
        else:
            reason = (
                EndReason.TERMINATED
                if terminals[end]
                else (EndReason.TIME_OUT if timeouts[end] else EndReason.COLLECTION_END)
            )
        states = np.concatenate([observations[start : end + 1], next_observations[end : end + 1]])
        padded_actions = np.concatenate([actions[start : end + 1], np.zeros_like(actions[:1])])
        padded_rewards = None if rewards is None else np.append(rewards[start : end + 1], np.float32(0))
        segments.append(Segment(states.astype(np.float32), padded_actions, padded_rewards, reason))
    return segments


def save_d4rl(arrays: dict[str, np.ndarray], path: str | Path) -> Path:
    """Writes the dict as ``.npz`` (uncompressed) or ``.h5``/``.hdf5`` (by the suffix of ``path``).

    Raises:
        DatasetError: On another suffix, or HDF5 without ``h5py``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".npz":
        with path.open("wb") as file:
            np.savez(file, **arrays)
        return path
    h5py = _h5py(path)
    with h5py.File(path, "w") as file:
        for key, value in arrays.items():
            file.create_dataset(key, data=value if value.dtype.kind != "U" else str(value))
    return path


def load_d4rl(path: str | Path) -> dict[str, np.ndarray]:
    """Reads a ``.npz`` or HDF5 file written by :func:`save_d4rl` or by D4RL's tools (``infos/*`` and
    ``metadata/*`` keys other than ours are ignored).

    Raises:
        DatasetError: On a missing file, another suffix, or HDF5 without ``h5py``.
    """
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path} does not exist; give the path of a .npz or .hdf5 file")
    keys = (*D4RL_KEYS, END_REASON_KEY, META_KEY)
    if path.suffix == ".npz":
        with np.load(path, allow_pickle=False) as file:
            return {key: file[key] for key in keys if key in file.files}
    h5py = _h5py(path)
    with h5py.File(path, "r") as file:
        return {key: np.asarray(file[key][()]) for key in keys if key in file}


def _h5py(path: Path) -> Any:
    if path.suffix not in (".h5", ".hdf5"):
        raise DatasetError(f"{path}: unknown file type {path.suffix!r}; use .npz, .h5 or .hdf5")
    try:
        import h5py
    except ImportError as error:
        raise DatasetError(
            f"{path}: HDF5 needs h5py (pip install 'mopo-wm[minari]' brings it); or use a .npz file"
        ) from error
    return h5py
