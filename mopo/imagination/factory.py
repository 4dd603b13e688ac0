"""``imagination_env`` and ``make_imagination_env``: an :class:`~mopo.imagination.env.ImaginationEnv` on a world
model's own dataset and split."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from envs.tasks.task import Task, make_task
from mopo.imagination.config import ImaginationConfig
from mopo.imagination.data import load_imagination_data
from mopo.imagination.env import ImaginationEnv
from mopo.imagination.penalty import resolve_penalty
from worldmodel.base.config import from_dict
from worldmodel.base.io import resolve_device
from worldmodel.base.ranges import check_ranges
from worldmodel.run.checkpoint import LoadedWorldModel, load_world_model


def make_imagination_env(
    config: ImaginationConfig, world_model: LoadedWorldModel, task: Task | None = None, data_path: str | None = None
) -> ImaginationEnv:
    """An :class:`ImaginationEnv` on the world model's own dataset and split (from its training config).

    Start histories come from ``config.start_split``; the range check and the penalty always use the training
    split's.

    Args:
        config: The imagined environment.
        world_model: A loaded world model (``worldmodel.run.checkpoint.load_world_model``).
        task: The task; None builds the one the model's dataset was collected on.
        data_path: The dataset folder, when it moved since training; None uses the training config's.

    Raises:
        ConfigError: If the training config has no data section.
        DatasetError: If the dataset is missing or does not give both splits.
    """
    data = load_imagination_data(world_model, resolve_device(config.device), data_path)
    windows = data.train if config.start_split == "train" else data.val
    penalty = resolve_penalty(config, world_model, data.train)  # whatever split the starts come from
    task = task or make_task(world_model.meta.task)
    return ImaginationEnv(config, world_model, task, windows, data.state_bounds, penalty)


def imagination_env(
    world_model: str | Path | LoadedWorldModel,
    *,
    task: Task | None = None,
    data_path: str | None = None,
    **settings: Any,
) -> ImaginationEnv:
    """An :class:`ImaginationEnv` from a world-model run folder, checkpoint or loaded model, with
    :class:`ImaginationConfig`'s fields as keywords (validated as a config file's are)::

        env = imagination_env("runs/wm/anymal_adaptive_quick", num_envs=256, penalty_lambda=1.0)

    Raises:
        ConfigError: On an unknown setting, a value of the wrong type or out of its range, or a missing or unsafe
            checkpoint.
    """
    config = from_dict(ImaginationConfig, settings, "imagination_env")
    check_ranges(config, "imagination")
    loaded = world_model
    if not isinstance(loaded, LoadedWorldModel):
        loaded = load_world_model(world_model, resolve_device(config.device))
    return make_imagination_env(config, loaded, task, data_path)
