"""Session fixtures for the MOPO tests: a tiny real Ant dataset (rsl-rl PPO in MuJoCo) and tiny world models."""

from __future__ import annotations

import copy
from collections.abc import Callable
from pathlib import Path

import pytest
import torch

from envs import make_task
from envs.collection.collect import CollectConfig, collect
from envs.tasks.task import Task
from mopo.imagination.config import ImaginationConfig
from mopo.imagination.env import ImaginationEnv
from worldmodel.base.config import to_dict
from worldmodel.data.dataset import TrajectoryDataset
from worldmodel.data.normalizer import Normalizer
from worldmodel.data.windows import DataConfig, WindowData, split_segments
from worldmodel.model.network import ModelConfig, WorldModel
from worldmodel.run.checkpoint import LoadedWorldModel

HISTORY = 32


@pytest.fixture(scope="session")
def ant_dataset(tmp_path_factory: pytest.TempPathFactory) -> TrajectoryDataset:
    """4 envs x 2 PPO iterations x 64 steps of Ant-v5, cut into segments of at most 48 rows."""
    out = tmp_path_factory.mktemp("mopo_collect")
    config = CollectConfig(
        num_envs=4, iterations=2, num_steps_per_env=64, max_segment_length=48, tensorboard=False, seed=1
    )
    summary = collect(config, out)
    return TrajectoryDataset.open(Path(summary["dataset"]))


@pytest.fixture(scope="session")
def train_windows(ant_dataset: TrajectoryDataset) -> WindowData:
    train_ids, _ = split_segments(ant_dataset.num_segments, 0.1, 0)
    normalizer = Normalizer.fit(ant_dataset, train_ids, "passthrough")
    return WindowData(ant_dataset, train_ids, normalizer, HISTORY // 2, HISTORY // 2, HISTORY // 2, "cpu")


@pytest.fixture(scope="session")
def world_model(ant_dataset: TrajectoryDataset, train_windows: WindowData) -> LoadedWorldModel:
    """A tiny random-weight ensemble (1 x 32 GRU, 3 heads, termination head) with the dataset's normalizer."""
    torch.manual_seed(0)
    config = ModelConfig(hidden_size=32, num_layers=1, num_heads=3, head_hidden=[32])
    meta = ant_dataset.meta
    model = WorldModel(config, meta.state_dim, meta.action_dim, meta.contact_dim, meta.has_termination).eval()
    data_config = DataConfig(
        path=str(ant_dataset.path),
        history=HISTORY // 2,
        forecast=HISTORY // 2,
        stride=HISTORY // 2,
        constant_dims="passthrough",
    )
    data = to_dict(data_config)
    return LoadedWorldModel(model, train_windows.normalizer, meta, {"data": data}, Path("random-weights"))


@pytest.fixture(scope="session")
def identity_world_model(world_model: LoadedWorldModel) -> LoadedWorldModel:
    """The tiny model with a zero last head layer: every member predicts the current state (zero residual)."""
    loaded = copy.deepcopy(world_model)
    with torch.no_grad():
        loaded.model.head[-1].weight.zero_()
        loaded.model.head[-1].bias.zero_()
    return loaded


@pytest.fixture(scope="session")
def task() -> Task:
    return make_task("ant")


EnvFactory = Callable[..., ImaginationEnv]


@pytest.fixture
def make_env(world_model: LoadedWorldModel, task: Task, train_windows: WindowData) -> EnvFactory:
    """``make_env(model=None, **config_changes)``: a small CPU ImaginationEnv (8 envs, history 32)."""

    def build(model: LoadedWorldModel | None = None, **changes: object) -> ImaginationEnv:
        fields: dict[str, object] = dict(num_envs=8, episode_length=20, history=HISTORY, device="cpu", seed=0)
        fields.update(changes)
        config = ImaginationConfig(**fields)  # type: ignore[arg-type]  # test helper; the dataclass validates
        return ImaginationEnv(config, model or world_model, task, train_windows)

    return build
