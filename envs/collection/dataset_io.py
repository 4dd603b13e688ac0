"""``mopo export-dataset`` / ``mopo import-dataset``: a dataset to and from Minari and D4RL-style files.

The conversions are :mod:`worldmodel.data.interchange` (D4RL-style dict, ``.npz`` / HDF5) and
:mod:`worldmodel.data.minari_io` (Minari); this module adds the task: an import needs one for the state layout and
termination, and it checks that the source's observation is that task's state (same width). An export records the
dataset's meta (task, dims, layout, contact width) in the file or the Minari dataset, so that its import needs no
``task=``; a source from elsewhere records none and is read as ``task=`` says (default ``ant27``). For MuJoCo data,
gymnasium's ``Ant-v5`` with ``include_cfrc_ext_in_observation=False`` observes exactly the ``ant27`` state;
``Ant-v5``'s default 105-dim observation is the ``ant`` state; ``HalfCheetah-v5``'s is ``halfcheetah``'s.
Contacts travel through Minari only (D4RL's dict has no key for them).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import gymnasium
import numpy as np

from envs.sim.make import make_env
from envs.tasks.task import make_task, task_names
from worldmodel.base.config import to_dict
from worldmodel.base.errors import ConfigError
from worldmodel.base.io import provenance
from worldmodel.data.dataset import TrajectoryDataset
from worldmodel.data.format import DatasetError, DatasetMeta
from worldmodel.data.interchange import (
    META_KEY,
    from_d4rl,
    load_d4rl,
    read_segments,
    save_d4rl,
    to_d4rl,
    write_segments,
)
from worldmodel.data.minari_io import META_KEY as MINARI_META_KEY
from worldmodel.data.minari_io import read_minari, write_minari

Format = Literal["npz", "hdf5", "minari"]
_FORMATS = ("npz", "hdf5", "minari")
DEFAULT_TASK = "ant27"
"""The task of a source that records none and is imported without ``task=``: the MBPO/MOPO Ant observation."""


def _check_format(kind: str, value: str) -> None:
    if value not in _FORMATS:
        raise ConfigError(f"{kind}.format: unknown format {value!r}; expected one of {list(_FORMATS)}")


@dataclass
class ExportConfig:
    """``mopo export-dataset``: one dataset folder written in another format."""

    dataset: str = ""
    """Source dataset folder (written by ``mopo collect`` or ``mopo import-dataset``)."""
    format: Format = "npz"
    """``npz`` or ``hdf5`` (the D4RL-style dict, :mod:`worldmodel.data.interchange`), or ``minari``."""
    path: str = ""
    """Output file for ``npz`` / ``hdf5`` (suffix .npz, or .h5 / .hdf5)."""
    minari_id: str = ""
    """Minari dataset id for ``minari``, ``[namespace/]name-v<version>``, e.g. ``mopo/ant27-collect-v0``."""
    minari_root: str = ""
    """Minari's dataset root folder; empty: ``MINARI_DATASETS_PATH`` or ``~/.minari/datasets``."""
    overwrite: bool = False
    """Replace an existing output file (Minari never replaces a dataset id; delete it with ``minari delete``)."""

    def __post_init__(self) -> None:
        _check_format("export", self.format)
        if not self.dataset:
            raise ConfigError("export.dataset: give the dataset folder to export (dataset=runs/collect/ant/dataset)")
        wanted = "minari_id" if self.format == "minari" else "path"
        if not getattr(self, wanted):
            raise ConfigError(f"export.{wanted}: required for format {self.format!r}")


@dataclass
class ImportConfig:
    """``mopo import-dataset``: a D4RL-style file or a Minari dataset written as a new dataset folder."""

    format: Format = "npz"
    """``npz`` or ``hdf5`` (a D4RL-style dict) or ``minari``."""
    path: str = ""
    """Input file for ``npz`` / ``hdf5``."""
    minari_id: str = ""
    """Minari dataset id for ``minari`` (loaded from the local root; never downloaded)."""
    minari_root: str = ""
    """Minari's dataset root folder; empty: ``MINARI_DATASETS_PATH`` or ``~/.minari/datasets``."""
    task: str = ""
    """Task whose state the source's observation is (``mopo tasks``); gives the layout and the termination. Empty:
    the task the source records (written by ``mopo export-dataset``), else ``ant27``. A task given that is not the
    recorded one is refused."""
    out: str = ""
    """New dataset folder (must not hold a dataset)."""

    def __post_init__(self) -> None:
        _check_format("import", self.format)
        if self.task and self.task not in task_names():
            raise ConfigError(f"import.task: unknown task {self.task!r}; known tasks are {task_names()}")
        wanted = "minari_id" if self.format == "minari" else "path"
        for name in (wanted, "out"):
            if not getattr(self, name):
                raise ConfigError(f"import.{name}: required for format {self.format!r}")


def export_dataset(config: ExportConfig) -> dict[str, Any]:
    """Writes ``config.dataset`` in ``config.format``.

    Returns:
        Summary: ``format``, ``written`` (file or Minari id), ``segments``, ``transitions``, ``missing`` (fields
        the dataset does not store and the export therefore lacks) and ``note`` (one line, empty when complete).

    Raises:
        DatasetError: On a damaged source, an existing output without ``overwrite``, or a Minari export of a
            dataset without rewards.
    """
    dataset = TrajectoryDataset.open(config.dataset)
    missing = dataset.missing_fields()
    if config.format == "minari":
        env, observation_space, action_space = _minari_spaces(dataset.meta)
        write_minari(
            read_segments(dataset),
            config.minari_id,
            root=config.minari_root or None,
            env=env,
            observation_space=observation_space,
            action_space=action_space,
            meta=dataset.meta,
            algorithm_name="mopo collect (rsl-rl PPO, every transition of its training)",
            author="mopo-wm",
            description=f"mopo-wm dataset {dataset.path} (task {dataset.meta.task})",
        )
        written = config.minari_id
    else:
        path = Path(config.path)
        if path.exists() and not config.overwrite:
            raise DatasetError(f"{path} exists; pass overwrite=true or choose another path")
        save_d4rl(to_d4rl(dataset), path)
        written = str(path)
    note = ""
    if missing:
        note = (
            f"{dataset.path} stores no {' and no '.join(missing)} (a format-1 dataset): the export has "
            + ("no rewards key" if "rewards" in missing else "rewards")
            + ("; timeouts marks every non-terminal segment end" if "end_reasons" in missing else "")
        )
    if dataset.meta.contact_dim and config.format != "minari":
        lost = f"a D4RL-style file has no contacts: the {dataset.meta.contact_dim} contact flags are left out"
        note = f"{note}; {lost}" if note else f"{lost} (format=minari keeps them)"
    return {
        "format": config.format,
        "written": written,
        "segments": dataset.num_segments,
        "transitions": dataset.num_transitions,
        "missing": missing,
        "note": note,
    }


def _minari_spaces(meta: DatasetMeta) -> tuple[Any, Any, Any]:
    """(env, observation space, action space) for Minari: the task's env where it observes the state, else Boxes."""
    observation = gymnasium.spaces.Box(-np.inf, np.inf, (meta.state_dim,), np.float32)
    if meta.task in task_names():
        env = make_env(make_task(meta.task))
        if env.observation_space.shape == (meta.state_dim,) and env.action_space.shape == (meta.action_dim,):
            return env, observation, env.action_space
        env.close()
    return None, observation, gymnasium.spaces.Box(-np.inf, np.inf, (meta.action_dim,), np.float32)


def import_dataset(config: ImportConfig) -> dict[str, Any]:
    """Reads the source and writes it as a new dataset for ``config.task``, or the task the source records.

    Returns:
        The new dataset's ``summary()`` plus ``source`` (what was read; ``recorded_task`` is the task the source
        records, None for one from elsewhere) and ``note`` (one line).

    Raises:
        DatasetError: If the source records another task than ``config.task``, its observation, action or contact
            width is not the task's (one line naming both), or the source is missing or damaged.
    """
    if config.format == "minari":
        segments, source = read_minari(config.minari_id, root=config.minari_root or None)
        where = f"Minari dataset {config.minari_id!r}"
        recorded = _recorded_meta(source.pop(MINARI_META_KEY), f"{where} metadata {MINARI_META_KEY!r}")
        has_rewards = True
    else:
        arrays = load_d4rl(config.path)
        where = config.path
        segments = from_d4rl(arrays, where)
        source = {"path": str(config.path), "keys": sorted(arrays)}
        raw = arrays.get(META_KEY)
        recorded = _recorded_meta(None if raw is None else str(raw), f"{where} key {META_KEY!r}")
        has_rewards = "rewards" in arrays
    source["recorded_task"] = None if recorded is None else recorded.task
    task = make_task(_task_name(config.task, recorded, where))
    contacts = segments[0].contacts if segments else None
    widths = {}
    if segments:
        widths["observation"] = (segments[0].states.shape[1], task.state_dim, "state")
        widths["action"] = (segments[0].actions.shape[1], task.action_dim, "action")
    if contacts is not None:  # a source without contacts imports without them (a world model then has no contact head)
        widths["contact"] = (contacts.shape[1], task.contact_dim, "contact")
    for name, (got, expected, ours) in widths.items():
        if got != expected:
            chosen = "" if config.task else f" (the source records no task; {DEFAULT_TASK} is the default)"
            raise DatasetError(
                f"{where}: {got}-dim {name}s, but task {task.name!r} has a {expected}-dim {ours}"
                + (f" ({list(task.layout.as_ranges())})" if ours == "state" else "")
                + f"{chosen}; choose with task= the task whose {ours} is the source's {name}"
            )
    meta = DatasetMeta(
        task=task.name,
        state_dim=task.state_dim,
        action_dim=task.action_dim,
        layout=task.layout.as_ranges(),
        contact_dim=0 if contacts is None else task.contact_dim,
        has_termination=task.has_termination,
        has_rewards=has_rewards,
        has_end_reasons=True,
        provenance=provenance({**to_dict(config), "source": source}, seed=0),
    )
    dataset = write_segments(config.out, meta, segments)
    env_id = source.get("env_id")
    note = ""
    if env_id is not None and env_id != getattr(task, "env_id", env_id):
        note = f"the source was collected in {env_id}, task {task.name!r} simulates {task.env_id}"
    if recorded is not None and recorded.contact_dim and contacts is None:
        note = f"the source has no contacts (its dataset had {recorded.contact_dim}): the dataset stores none"
    if not has_rewards:
        note = "the source has no rewards: the dataset stores none"
    return {**dataset.summary(), "source": source, "note": note}


def _recorded_meta(raw: str | dict[str, Any] | None, where: str) -> DatasetMeta | None:
    """The meta an export recorded of its dataset: ``raw`` is its JSON text or data, None where none is recorded."""
    if isinstance(raw, str):
        try:
            raw = json.loads(raw)
        except json.JSONDecodeError as error:
            raise DatasetError(f"{where} is not valid JSON ({error}); the file is damaged: export it again") from error
    return None if raw is None else DatasetMeta.from_dict(raw, where)


def _task_name(given: str, recorded: DatasetMeta | None, where: str) -> str:
    """The task to import as: the one given, which must be the recorded one where the source records a task."""
    if recorded is None:
        return given or DEFAULT_TASK
    if given and given != recorded.task:
        raise DatasetError(
            f"{where} records task {recorded.task!r} (written by mopo export-dataset) but task={given!r} was given; "
            f"leave task out or give task={recorded.task}"
        )
    if recorded.task not in task_names():
        raise DatasetError(
            f"{where} records task {recorded.task!r}, which is not installed (known tasks: {task_names()}); "
            "install the package that registers it"
        )
    return recorded.task
