"""A dataset as a Minari dataset (the Farama Foundation's offline-RL standard), and back; needs ``minari[hdf5]``.

One segment is one Minari episode: ``observations`` (L, D) are the states, ``actions`` (L - 1, A), ``rewards``,
``terminations`` and ``truncations`` (L - 1,) with the last termination set for a TERMINATED segment and the last
truncation for any other end (time-out, cut at the segment cap, end of collection); the exact
:class:`~worldmodel.data.dataset.EndReason` rides along as ``infos["end_reason"]`` (L,) uint8 (0 but for the last entry),
and the contact flags, where the dataset has them, as ``infos["contacts"]`` (L, C) float32. Episodes from elsewhere
(e.g. Minari's ``DataCollector``) have no such infos: their reason is read from the flags (TERMINATED, else
TIME_OUT if truncated, else COLLECTION_END), and they have no contacts.

The dataset's own ``meta.json`` (task, dims, state layout, contact width, provenance) rides along in the Minari
dataset's metadata (``metadata.json``, ``MinariDataset.storage.metadata``) under ``"worldmodel_meta"``, as a
JSON object; that is how ``mopo import-dataset`` knows the task of a dataset that ``mopo export-dataset`` wrote.

Minari keeps datasets under one root folder, read from ``MINARI_DATASETS_PATH`` when each of its functions runs;
``root`` sets that variable for the duration of a call and restores it after.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from worldmodel.data.format import DatasetError, DatasetMeta, EndReason
from worldmodel.data.interchange import Segment

END_REASON_INFO = "end_reason"
CONTACTS_INFO = "contacts"
META_KEY = "worldmodel_meta"
"""Key of the source dataset's meta in the Minari dataset's metadata (the name D4RL-style files use, unprefixed)."""


def _minari() -> Any:
    try:
        import minari
    except ImportError as error:
        raise DatasetError("Minari datasets need the minari package: pip install 'mopo-wm[minari]'") from error
    return minari


@contextlib.contextmanager
def minari_root(root: str | Path | None) -> Iterator[None]:
    """Points Minari at ``root`` (``MINARI_DATASETS_PATH``) inside the block; None keeps Minari's own default."""
    if root is None:
        yield
        return
    previous = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(Path(root).resolve())
    try:
        yield
    finally:
        if previous is None:
            del os.environ["MINARI_DATASETS_PATH"]
        else:
            os.environ["MINARI_DATASETS_PATH"] = previous


def write_minari(
    segments: Iterable[Segment],
    dataset_id: str,
    *,
    root: str | Path | None = None,
    env: Any = None,
    observation_space: Any = None,
    action_space: Any = None,
    meta: DatasetMeta | None = None,
    **metadata: Any,
) -> Any:
    """Creates the Minari dataset ``dataset_id`` with ``minari.create_dataset_from_buffers``; returns it.

    Args:
        segments: Segments with rewards.
        dataset_id: Minari id, ``[namespace/]name-v<version>``.
        root: Minari's dataset root; None: Minari's default (``~/.minari/datasets``).
        env: The gymnasium env (or id, or spec) the data belongs to, recorded as the dataset's env spec; None
            records none, and then ``observation_space`` and ``action_space`` are required.
        observation_space, action_space: gymnasium spaces; default the env's.
        meta: The source dataset's meta, recorded under :data:`META_KEY`; None records none.
        **metadata: Minari's other metadata arguments (``author``, ``description``, ``algorithm_name``, ...).

    Raises:
        DatasetError: On a segment without rewards, or an id Minari already holds.
    """
    minari = _minari()
    buffers = [_episode_buffer(index, segment) for index, segment in enumerate(segments)]
    with minari_root(root):
        try:
            dataset = minari.create_dataset_from_buffers(
                dataset_id,
                buffers,
                env=env,
                observation_space=observation_space,
                action_space=action_space,
                **metadata,
            )
        except ValueError as error:
            raise DatasetError(f"Minari dataset {dataset_id!r}: {error}") from error
        if meta is not None:  # through JSON text: provenance may hold values JSON has no type for (paths)
            dataset.storage.update_metadata({META_KEY: json.loads(json.dumps(meta.to_dict(), default=str))})
    return dataset


def _episode_buffer(index: int, segment: Segment) -> Any:
    """Segment ``index`` as Minari's ``EpisodeBuffer`` (module docstring); raises DatasetError without rewards."""
    from minari.data_collector import EpisodeBuffer

    if segment.rewards is None:
        raise DatasetError(
            f"segment {index} has no rewards: Minari episodes need per-step rewards; export to .npz instead"
        )
    steps = len(segment.states) - 1
    last = np.zeros(steps, dtype=bool)
    last[-1] = True
    reason = np.zeros(steps + 1, dtype=np.uint8)
    reason[-1] = segment.end_reason
    terminal = segment.end_reason == EndReason.TERMINATED
    infos = {END_REASON_INFO: reason}
    if segment.contacts is not None:
        infos[CONTACTS_INFO] = np.asarray(segment.contacts, dtype=np.float32)
    return EpisodeBuffer(
        id=index,
        observations=np.asarray(segment.states, dtype=np.float32),
        actions=np.asarray(segment.actions[:-1], dtype=np.float32),
        rewards=np.asarray(segment.rewards[:-1], dtype=np.float64),
        terminations=last & terminal,
        truncations=last & (not terminal),
        infos=infos,
    )


def read_minari(dataset_id: str, root: str | Path | None = None) -> tuple[list[Segment], dict[str, Any]]:
    """Loads ``dataset_id`` with ``minari.load_dataset`` (local only, never downloads).

    Returns:
        The episodes as segments, and a description: ``env_id`` (None without an env spec), ``env_kwargs``,
        ``observation_shape``, ``action_shape``, ``episodes``, ``steps``, ``minari_version``, and
        ``worldmodel_meta``: the recorded meta of the dataset it was exported from (a plain dict; None for a Minari
        dataset from elsewhere).

    Raises:
        DatasetError: If the dataset is not under the root, or its observations or actions are not flat boxes.
    """
    minari = _minari()
    with minari_root(root):
        try:
            dataset = minari.load_dataset(dataset_id, download=False)
        except FileNotFoundError as error:
            raise DatasetError(f"Minari dataset {dataset_id!r}: {error}") from error
        spec = dataset.env_spec
        info = {
            "env_id": spec.id if spec is not None else None,
            "env_kwargs": dict(spec.kwargs) if spec is not None else {},
            "observation_shape": getattr(dataset.observation_space, "shape", None),
            "action_shape": getattr(dataset.action_space, "shape", None),
            "episodes": dataset.total_episodes,
            "steps": dataset.total_steps,
            "minari_version": dataset.minari_version,
            META_KEY: dataset.storage.metadata.get(META_KEY),
        }
        for key in ("observation_shape", "action_shape"):
            shape = info[key]
            if shape is None or len(shape) != 1:
                raise DatasetError(
                    f"Minari dataset {dataset_id!r}: {key} is {shape}; only flat Box observations and actions "
                    "can become states and actions"
                )
        segments = [_segment(episode) for episode in dataset.iterate_episodes()]
    return segments, info


def _segment(episode: Any) -> Segment:
    states = np.asarray(episode.observations, dtype=np.float32)
    actions = np.asarray(episode.actions, dtype=np.float32)
    terminated, truncated = bool(episode.terminations[-1]), bool(episode.truncations[-1])
    infos = episode.infos if isinstance(episode.infos, dict) else {}
    codes, contacts = infos.get(END_REASON_INFO), infos.get(CONTACTS_INFO)
    if codes is not None and int(np.asarray(codes)[-1]):
        reason = EndReason(int(np.asarray(codes)[-1]))
    else:
        reason = EndReason.TERMINATED if terminated else (EndReason.TIME_OUT if truncated else EndReason.COLLECTION_END)
    return Segment(
        states,
        np.concatenate([actions, np.zeros_like(actions[:1])]),
        np.append(np.asarray(episode.rewards, dtype=np.float32), np.float32(0)),
        reason,
        None if contacts is None else np.asarray(contacts, dtype=np.float32),
    )
