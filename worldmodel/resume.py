"""Exact resume of a world-model training run: whether a checkpoint may continue it, and the RNG state it carries.

A run continues from a checkpoint only when the checkpoint was written for the same dataset layout and data,
the same config up to :data:`~worldmodel.train_config.RESUMABLE_CHANGES` and the same resolved schedule; a key the
schema gained since the checkpoint was written counts at its default (which keeps what the code did before). With
the RNG states restored (the minibatch generator, torch's CPU and CUDA generators), the resumed run draws what
the uninterrupted one would have drawn.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from worldmodel.checkpoint import check_checkpoint_fits
from worldmodel.config import changed_keys, from_dict, to_dict
from worldmodel.dataset import TrajectoryDataset
from worldmodel.errors import ConfigError
from worldmodel.horizon import TruncationConfig
from worldmodel.train_config import RESUMABLE_CHANGES, TrainConfig


def data_counts(dataset: TrajectoryDataset) -> dict[str, int]:
    """Segments and rows of the dataset, recorded in a checkpoint: data appended since would move the split."""
    return {"segments": dataset.num_segments, "rows": dataset.num_rows}


def check_resumable(
    state: dict[str, Any],
    path: Path,
    config: TrainConfig,
    dataset: TrajectoryDataset,
    resolved_schedule: TruncationConfig,
) -> None:
    """Refuses a checkpoint that would not continue this run as if it had never stopped.

    Args:
        state: The checkpoint (:func:`~worldmodel.checkpoint.load_checkpoint`).
        path: Where it was read from (named in the errors).
        config: The config of the run resuming it.
        dataset: The run's dataset.
        resolved_schedule: The run's schedule with its threshold and recording filled in.

    Raises:
        ConfigError: If the checkpoint was written for another dataset layout or other data, by a different config
            (keys named) or with a different resolved schedule.
    """
    check_checkpoint_fits(state, dataset.meta, str(path))
    saved = to_dict(from_dict(TrainConfig, state["config"], f"{path}: config"))  # keys added since: their defaults
    changed = changed_keys(saved, to_dict(config), RESUMABLE_CHANGES)
    if changed:
        raise ConfigError(
            f"{path} was written with a different config (changed: {changed}); "
            "use a new run_dir or the same config to resume"
        )
    counts = data_counts(dataset)
    if state["data_counts"] != counts:
        raise ConfigError(
            f"{path} was trained on {state['data_counts']} of {config.data.path} but it now holds {counts}; "
            "the split and normalization would change, so start a new run_dir"
        )
    saved_schedule = to_dict(from_dict(TruncationConfig, state["resolved_schedule"], f"{path}: resolved_schedule"))
    resolved = changed_keys(saved_schedule, to_dict(resolved_schedule), ("iterations",))
    if resolved:
        raise ConfigError(
            f"{path}: the schedule it trained with differs in {resolved} (e.g. an edited threshold_file); "
            "restore it or start a new run_dir"
        )


def rng_state(generator: torch.Generator) -> dict[str, Any]:
    """The RNG states a checkpoint carries: the minibatch generator, torch's CPU generator and every CUDA one."""
    return {
        "generator": generator.get_state(),
        "torch": torch.get_rng_state(),
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else None,
    }


def restore_rng(state: dict[str, Any], generator: torch.Generator) -> None:
    """Restores what :func:`rng_state` recorded (the CUDA states only where CUDA is available)."""
    generator.set_state(state["generator"])
    torch.set_rng_state(state["torch"])
    if state["cuda"] is not None and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])
