"""Recurrent ensemble world models trained from logged trajectories, with adaptive rollout truncation.

The public API (the rooms' modules stay importable but are not promised)::

    from worldmodel import TrainConfig, Trainer, TrajectoryDataset, load_config, load_world_model

    dataset = TrajectoryDataset.open("runs/collect/ant/dataset")          # a dataset folder
    config = load_config(TrainConfig, ["configs/ant/wm.yaml", "configs/wm/adaptive.yaml"], ["iterations=10"])
    trainer = Trainer(config)
    trainer.resume_if_possible()                                        # exact resume from run_dir
    metrics = trainer.fit()                                             # writes run_dir/checkpoint.pt
    model = load_world_model(config.run_dir)                            # LoadedWorldModel: model, normalizer, meta

Rooms, lowest first: ``base``, ``data``, ``model``, ``truncation``, ``run``, ``evaluation``, ``training`` (each
``__init__`` says what lives there and what it may import). Imports nothing from :mod:`envs` or :mod:`mopo`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from worldmodel.base.exports import lazy_exports

if TYPE_CHECKING:
    from worldmodel.base.config import load_config
    from worldmodel.base.errors import ConfigError
    from worldmodel.data.dataset import TrajectoryDataset
    from worldmodel.evaluation.evaluate import EvalConfig, evaluate_runs
    from worldmodel.model.network import ModelConfig, WorldModel
    from worldmodel.run.checkpoint import LoadedWorldModel, load_world_model
    from worldmodel.run.train_config import TrainConfig
    from worldmodel.training.trainer import Trainer

_EXPORTS = {
    "ConfigError": "worldmodel.base.errors",
    "load_config": "worldmodel.base.config",
    "TrajectoryDataset": "worldmodel.data.dataset",
    "ModelConfig": "worldmodel.model.network",
    "WorldModel": "worldmodel.model.network",
    "TrainConfig": "worldmodel.run.train_config",
    "LoadedWorldModel": "worldmodel.run.checkpoint",
    "load_world_model": "worldmodel.run.checkpoint",
    "Trainer": "worldmodel.training.trainer",
    "EvalConfig": "worldmodel.evaluation.evaluate",
    "evaluate_runs": "worldmodel.evaluation.evaluate",
}
__all__ = [
    "ConfigError",
    "EvalConfig",
    "LoadedWorldModel",
    "ModelConfig",
    "TrainConfig",
    "Trainer",
    "TrajectoryDataset",
    "WorldModel",
    "evaluate_runs",
    "load_config",
    "load_world_model",
]
__getattr__ = lazy_exports(__name__, globals(), _EXPORTS)
