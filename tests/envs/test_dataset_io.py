"""export-dataset / import-dataset on real data: a tiny real collection, and a Minari dataset of Ant-v5."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import gymnasium
import numpy as np
import pytest

from envs.collection.collect import CollectConfig, collect
from envs.collection.dataset_io import ExportConfig, ImportConfig, export_dataset, import_dataset
from tests.worldmodel.test_trainer import TINY
from worldmodel.base.config import load_config
from worldmodel.base.errors import ConfigError
from worldmodel.data.dataset import TrajectoryDataset
from worldmodel.data.format import DatasetError

COLUMNS = ("segment_lengths", "states", "actions", "rewards", "terminated", "contacts", "segment_end_reasons")


def tiny_collection(out: Path, task: str, **sizes: int) -> Path:
    """A real collection of ``task``: 4 envs, 2 PPO iterations of 40 steps, segments of at most 30 rows."""
    fields = {**dict(num_envs=4, iterations=2, num_steps_per_env=40, max_segment_length=30), **sizes}
    config = CollectConfig(task=task, tensorboard=False, **fields)  # type: ignore[arg-type]  # ints; checked there
    return Path(collect(config, out)["dataset"])


@pytest.fixture(scope="module")
def collected(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tiny_collection(tmp_path_factory.mktemp("collect"), "ant27")


def assert_same(first: TrajectoryDataset, second: TrajectoryDataset) -> None:
    for name in COLUMNS:
        np.testing.assert_array_equal(getattr(first, name), getattr(second, name), err_msg=name)


def test_npz_round_trip_of_a_real_collection(collected: Path, tmp_path: Path) -> None:
    file = tmp_path / "ant27.npz"
    summary = export_dataset(load_config(ExportConfig, None, [f"dataset={collected}", f"path={file}"]))
    assert summary["missing"] == [] and summary["note"] == "" and summary["transitions"] == 320
    imported = import_dataset(ImportConfig(format="npz", path=str(file), out=str(tmp_path / "back")))  # task recorded
    original = TrajectoryDataset.open(collected)
    assert_same(original, TrajectoryDataset.open(tmp_path / "back"))
    assert imported["task"] == imported["source"]["recorded_task"] == "ant27"
    assert imported["end_reasons"] == original.summary()["end_reasons"]
    assert set(imported["end_reasons"]) == {"terminated", "time_out", "segment_cap", "collection_end"}
    with pytest.raises(DatasetError, match="exists; pass overwrite=true"):
        export_dataset(ExportConfig(dataset=str(collected), path=str(file)))


def test_minari_round_trip_of_a_real_collection(collected: Path, tmp_path: Path) -> None:
    minari = pytest.importorskip("minari")
    root = tmp_path / "minari"
    with pytest.warns(UserWarning):  # Minari's advice to give an author e-mail and a code permalink
        export_dataset(
            ExportConfig(dataset=str(collected), format="minari", minari_id="mopo/ant27-v0", minari_root=str(root))
        )
    imported = ImportConfig(format="minari", minari_id="mopo/ant27-v0", minari_root=str(root), out=str(tmp_path / "b"))
    summary = import_dataset(imported)
    assert_same(TrajectoryDataset.open(collected), TrajectoryDataset.open(tmp_path / "b"))
    assert summary["source"]["env_id"] == "Ant-v5" and summary["note"] == ""
    assert summary["source"]["recorded_task"] == "ant27"
    # The env spec Minari recorded is the task's: the 27-dim observation, recoverable by Minari itself.
    assert summary["source"]["env_kwargs"]["include_cfrc_ext_in_observation"] is False
    with_root = pytest.MonkeyPatch.context()
    with with_root as patch:
        patch.setenv("MINARI_DATASETS_PATH", str(root))
        assert minari.load_dataset("mopo/ant27-v0").recover_environment().observation_space.shape == (27,)


@pytest.mark.parametrize(("task", "contact_dim"), [("anymal", 8), ("ant", 0)])
def test_minari_round_trip_needs_no_task(task: str, contact_dim: int, tmp_path: Path) -> None:
    # ANYmal: 45-dim state and 8 contact flags; Ant: 105-dim state, which the import's default (ant27) refuses.
    pytest.importorskip("minari")
    original = TrajectoryDataset.open(tiny_collection(tmp_path / "collect", task, iterations=1, num_steps_per_env=24))
    root = tmp_path / "minari"
    with pytest.warns(UserWarning):  # Minari's advice to give an author e-mail and a code permalink
        export_dataset(
            ExportConfig(dataset=str(original.path), format="minari", minari_id="mopo/x-v0", minari_root=str(root))
        )
    summary = import_dataset(
        ImportConfig(format="minari", minari_id="mopo/x-v0", minari_root=str(root), out=str(tmp_path / "back"))
    )
    back = TrajectoryDataset.open(tmp_path / "back")
    assert_same(original, back)
    assert back.meta.structure() == original.meta.structure()  # task, dims, layout, contact width, columns
    assert (summary["task"], summary["contact_dim"], summary["source"]["recorded_task"]) == (task, contact_dim, task)
    with pytest.raises(DatasetError, match=rf"records task '{task}' .* but task='halfcheetah' was given") as error:
        import_dataset(
            ImportConfig(
                format="minari",
                minari_id="mopo/x-v0",
                minari_root=str(root),
                task="halfcheetah",
                out=str(tmp_path / "x"),
            )
        )
    assert "\n" not in str(error.value) and not (tmp_path / "x").exists()
    # A D4RL-style file has no key for contacts: the export and the import both say so in their note.
    exported = export_dataset(ExportConfig(dataset=str(original.path), path=str(tmp_path / "x.npz")))
    imported = import_dataset(ImportConfig(format="npz", path=str(tmp_path / "x.npz"), out=str(tmp_path / "npz")))
    assert imported["task"] == task and imported["contact_dim"] == 0
    assert ("contact" in exported["note"]) == ("contact" in imported["note"]) == (contact_dim > 0)


def minari_ant_dataset(root: Path, dataset_id: str, steps: int, **env_options: object) -> list[str]:
    """A Minari dataset written by Minari's own API from gymnasium's Ant-v5 under random actions; the last episode
    is cut off unfinished. Returns how each episode ended ("terminated", "truncated", "neither")."""
    minari = pytest.importorskip("minari")
    from minari.data_collector import EpisodeBuffer

    env = gymnasium.make("Ant-v5", max_episode_steps=100, **env_options)
    env.action_space.seed(0)
    buffers, observations = [], [env.reset(seed=0)[0]]
    actions, rewards, terminations, truncations = [], [], [], []

    def episode() -> EpisodeBuffer:
        return EpisodeBuffer(
            id=len(buffers),
            observations=np.array(observations),
            actions=np.array(actions),
            rewards=rewards,
            terminations=terminations,
            truncations=truncations,
        )

    for _ in range(steps):
        action = env.action_space.sample()
        observation, reward, terminated, truncated, _ = env.step(action)
        observations.append(observation)
        actions.append(action)
        rewards.append(reward)
        terminations.append(terminated)
        truncations.append(truncated)
        if terminated or truncated:
            buffers.append(episode())
            observations, actions, rewards, terminations, truncations = [env.reset()[0]], [], [], [], []
    if actions:
        buffers.append(episode())
    with pytest.MonkeyPatch.context() as patch, pytest.warns(UserWarning):
        patch.setenv("MINARI_DATASETS_PATH", str(root))
        minari.create_dataset_from_buffers(dataset_id, buffers, env=env, algorithm_name="random")
    ends = {(True, False): "terminated", (False, True): "truncated", (False, False): "neither"}
    return [ends[(b.terminations[-1], b.truncations[-1])] for b in buffers]


def test_minari_ant_v5_imports_as_ant27_and_trains_a_world_model(tmp_path: Path) -> None:
    from worldmodel.run.train_config import TrainConfig
    from worldmodel.training.trainer import Trainer

    root = tmp_path / "minari"
    ends = minari_ant_dataset(root, "test/ant-random-v0", 300, include_cfrc_ext_in_observation=False)
    config = ImportConfig(
        format="minari", minari_id="test/ant-random-v0", minari_root=str(root), out=str(tmp_path / "d")
    )
    summary = import_dataset(config)
    assert summary["transitions"] == 300 and summary["segments"] == len(ends) and summary["state_dim"] == 27
    counts = summary["end_reasons"]
    assert (counts["terminated"], counts["time_out"]) == (ends.count("terminated"), ends.count("truncated"))
    assert counts["collection_end"] == ends.count("neither") == 1
    data = [f"data.path={tmp_path / 'd'}", "data.history=4", "data.forecast=4", "data.stride=4"]
    overrides = [*TINY, *data, f"run_dir={tmp_path / 'run'}", "truncation.fixed_horizon=4", "log.val_windows=4"]
    metrics = Trainer(load_config(TrainConfig, None, overrides)).fit()
    assert np.isfinite(metrics["world_model/val_rmse_mean"])


def test_minari_dataset_from_elsewhere_needs_its_task(tmp_path: Path) -> None:
    # Minari's own writer records no task: without task= it is read as ant27 and refused in one line; with task= it
    # imports.
    root = tmp_path / "minari"
    minari_ant_dataset(root, "test/ant105-v0", 20)
    config = ImportConfig(format="minari", minari_id="test/ant105-v0", minari_root=str(root), out=str(tmp_path / "d"))
    with pytest.raises(DatasetError, match=r"105-dim observations, but task 'ant27' has a 27-dim state") as error:
        import_dataset(config)
    assert "\n" not in str(error.value) and "records no task" in str(error.value)
    assert not (tmp_path / "d").exists()
    summary = import_dataset(replace(config, task="ant"))
    assert summary["task"] == "ant" and summary["state_dim"] == 105 and summary["source"]["recorded_task"] is None


def test_config_errors_are_named() -> None:
    with pytest.raises(ConfigError, match=r"export.format: unknown format 'csv'"):
        ExportConfig(dataset="d", format="csv", path="x")  # type: ignore[arg-type]  # the error is the point
    with pytest.raises(ConfigError, match=r"export.minari_id: required"):
        ExportConfig(dataset="d", format="minari")
    with pytest.raises(ConfigError, match=r"import.task: unknown task 'nope'"):
        ImportConfig(path="x.npz", out="d", task="nope")


def test_cli_export_and_import_round_trip(collected: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from mopo.cli.main import main

    file, back = tmp_path / "cli.npz", tmp_path / "cli_back"
    assert main(["export-dataset", f"dataset={collected}", f"path={file}"]) == 0
    assert main(["import-dataset", "format=npz", f"path={file}", "task=ant27", f"out={back}"]) == 0
    assert_same(TrajectoryDataset.open(collected), TrajectoryDataset.open(back))
    # A wrong task is one line on stderr and exit code 2, not a traceback.
    assert main(["import-dataset", "format=npz", f"path={file}", "task=anymal", f"out={tmp_path / 'x'}"]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
