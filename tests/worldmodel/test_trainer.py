"""The world-model trainer: phases, truncation accounting, calibration, checkpoints and resume, bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from worldmodel.calibrate import CalibrateConfig, calibrate
from worldmodel.checkpoint import load_world_model
from worldmodel.config import load_config
from worldmodel.dataset import TrajectoryDataset
from worldmodel.dataset_format import DatasetMeta
from worldmodel.dataset_writer import DatasetWriter
from worldmodel.errors import ConfigError
from worldmodel.io import provenance
from worldmodel.metrics import read_jsonl
from worldmodel.thresholds import lookup_threshold
from worldmodel.train_config import TrainConfig
from worldmodel.trainer import Trainer

STATE_DIM, ACTION_DIM = 4, 2


def write_linear_dataset(path: Path, segments: int = 64, length: int = 128, seed: int = 0) -> Path:
    """Segments of a stable linear system s' = A s + B a (+ small noise), with termination flags."""
    rng = np.random.default_rng(seed)
    a_matrix = 0.95 * np.linalg.qr(rng.normal(size=(STATE_DIM, STATE_DIM)))[0]
    b_matrix = 0.3 * rng.normal(size=(STATE_DIM, ACTION_DIM))
    meta = DatasetMeta(
        task="linear",
        state_dim=STATE_DIM,
        action_dim=ACTION_DIM,
        layout={"position": (0, 2), "velocity": (2, 4)},
        has_termination=True,
        provenance=provenance({"system": "linear"}, seed),
    )
    with DatasetWriter(path, meta) as writer:
        for _ in range(segments):
            states = np.zeros((length, STATE_DIM))
            actions = rng.uniform(-1, 1, (length, ACTION_DIM))
            states[0] = rng.normal(size=STATE_DIM)
            for t in range(length - 1):
                states[t + 1] = a_matrix @ states[t] + b_matrix @ actions[t] + 0.01 * rng.normal(size=STATE_DIM)
            writer.append_segment(states, actions, terminated=np.zeros(length, dtype=bool))
    return path


@pytest.fixture(scope="module")
def dataset_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_linear_dataset(tmp_path_factory.mktemp("data") / "linear")


TINY = [
    "data.val_fraction=0.25",
    "device=cpu",
    "model.hidden_size=16",
    "model.num_layers=1",
    "model.num_heads=3",
    "model.head_hidden=[16]",
    "truncation.mode=fixed",
    "truncation.iterations=8",
    "truncation.warmup_single_iterations=3",
    "truncation.warmup_full_iterations=2",
    "optim.batch_size=8",
    "optim.minibatches_per_iteration=2",
    "log.val_windows=16",
    "log.checkpoint_interval=2",
    "log.tensorboard=false",
]


def tiny_config(dataset_path: Path, run_dir: Path, *overrides: str) -> TrainConfig:
    return load_config(TrainConfig, None, [f"data.path={dataset_path}", f"run_dir={run_dir}", *TINY, *overrides])


def test_fixed_schedule_accounting_and_logs(dataset_path: Path, tmp_path: Path) -> None:
    config = tiny_config(dataset_path, tmp_path / "run", "truncation.mode=fixed", "truncation.fixed_horizon=8")
    trainer = Trainer(config)
    trainer.fit()
    # 3 single-step + 2 full-horizon (32) + 3 main at 8 steps, as in the paper's accounting.
    assert trainer.cumulative_rollout_steps == 3 * 1 + 2 * 32 + 3 * 8
    assert trainer.rollout_lengths == [1, 1, 1, 32, 32, 8, 8, 8]
    rows = read_jsonl(tmp_path / "run" / "metrics.jsonl")
    assert [row["step"] for row in rows] == list(range(1, 9))
    assert rows[-1]["world_model/cumulative_rollout_steps"] == 91
    assert rows[-1]["world_model/cumulative_flops"] > rows[0]["world_model/cumulative_flops"] > 0
    assert len([key for key in rows[-1] if key.startswith("world_model/val_rmse/step_")]) == 32
    assert (tmp_path / "run" / "calibration.json").exists()


@pytest.mark.parametrize(("threshold", "expected"), [(0.0, 4), (1e9, 32)])
def test_adaptive_truncation_bounds(dataset_path: Path, tmp_path: Path, threshold: float, expected: int) -> None:
    """T = 0 stops every rollout at h_min = 4; an unreachable T runs to h_max = 32."""
    config = tiny_config(
        dataset_path, tmp_path / "run", "truncation.mode=adaptive", f"truncation.threshold={threshold}"
    )
    trainer = Trainer(config)
    trainer.fit()
    assert trainer.rollout_lengths[5:] == [expected] * 3


def test_scripted_replays_a_recorded_adaptive_run(dataset_path: Path, tmp_path: Path) -> None:
    adaptive = Trainer(
        tiny_config(dataset_path, tmp_path / "adaptive", "truncation.mode=adaptive", "truncation.threshold=0.3")
    )
    adaptive.fit()
    scripted = Trainer(
        tiny_config(
            dataset_path,
            tmp_path / "scripted",
            "truncation.mode=scripted",
            f"truncation.scripted_from={tmp_path / 'adaptive'}",
        )
    )
    scripted.fit()
    assert scripted.rollout_lengths == [round(length) for length in adaptive.rollout_lengths]
    with pytest.raises(ConfigError, match="scripted_from"):
        Trainer(tiny_config(dataset_path, tmp_path / "x", "truncation.mode=scripted"))


def test_single_step_warmup_learns_the_linear_system(dataset_path: Path, tmp_path: Path) -> None:
    config = tiny_config(
        dataset_path,
        tmp_path / "run",
        "truncation.mode=fixed",
        "truncation.iterations=100",
        "truncation.warmup_single_iterations=100",
        "truncation.warmup_full_iterations=0",
        "loss.state=mse",
        "optim.batch_size=32",
        "optim.lr=3e-3",
        "log.eval_interval=100",
    )
    trainer = Trainer(config)
    before = trainer.validate()["world_model/val_rmse/step_01"]
    after = trainer.fit()["world_model/val_rmse/step_01"]
    # The predict-the-mean floor is about 1.0 in z-scored units. 100 single-step iterations on ~190 windows
    # (one target each) bring the one-step error of this small GRU to about 0.25; 0.5 leaves seed margin
    # while still failing for a model that does not learn (it starts at about 1.4).
    assert after < 0.5 < before


def test_bootstrap_counts_differ_per_head_and_follow_the_seed(dataset_path: Path, tmp_path: Path) -> None:
    counts = Trainer(tiny_config(dataset_path, tmp_path / "a")).bootstrap_counts
    assert counts.shape[0] == 3
    num_windows = counts.shape[1]
    assert torch.all(counts.sum(dim=1) == num_windows)
    assert not torch.equal(counts[0], counts[1]) and not torch.equal(counts[1], counts[2])
    assert torch.equal(counts, Trainer(tiny_config(dataset_path, tmp_path / "b")).bootstrap_counts)


def test_calibration_is_the_median_over_full_warmup_iterations(dataset_path: Path, tmp_path: Path) -> None:
    trainer = Trainer(tiny_config(dataset_path, tmp_path / "run"))
    trainer.warmup_uncertainty = [[0.1, 0.5, 0.9], [0.3, 0.2, 0.1], [0.2, 0.4, 0.6]]
    assert trainer.calibration() == pytest.approx({"anchor@1": 0.2, "anchor@2": 0.4, "anchor@3": 0.6})


def test_resume_continues_as_if_never_stopped(dataset_path: Path, tmp_path: Path) -> None:
    straight = Trainer(
        tiny_config(dataset_path, tmp_path / "straight", "truncation.mode=adaptive", "truncation.threshold=0.01")
    )
    straight.fit()

    interrupted = Trainer(
        tiny_config(dataset_path, tmp_path / "resumed", "truncation.mode=adaptive", "truncation.threshold=0.01")
    )
    for _ in range(4):
        interrupted.train_iteration()
    interrupted.save_checkpoint(tmp_path / "resumed" / "checkpoint.pt")
    resumed = Trainer(
        tiny_config(dataset_path, tmp_path / "resumed", "truncation.mode=adaptive", "truncation.threshold=0.01")
    )
    assert resumed.resume_if_possible() and resumed.iteration == 4
    resumed.fit()
    for a, b in zip(straight.model.parameters(), resumed.model.parameters(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert resumed.rollout_lengths == straight.rollout_lengths
    assert resumed.cumulative_flops == straight.cumulative_flops


def test_resume_counts_keys_added_since_at_their_defaults(dataset_path: Path, tmp_path: Path) -> None:
    # A checkpoint written before model.uncertainty_dims and truncation.alpha existed resumes under the defaults,
    # which keep what the code did then; another value than the default is still a change.
    config = ("truncation.mode=adaptive", "truncation.threshold=0.01")
    path = tmp_path / "run" / "checkpoint.pt"
    Trainer(tiny_config(dataset_path, tmp_path / "run", *config)).save_checkpoint(path)
    state = torch.load(path, weights_only=True)
    del state["config"]["model"]["uncertainty_dims"], state["config"]["truncation"]["alpha"]
    del state["resolved_schedule"]["alpha"]
    torch.save(state, path)
    assert Trainer(tiny_config(dataset_path, tmp_path / "run", *config)).resume_if_possible()
    with pytest.raises(ConfigError, match=r"changed: \['model.uncertainty_dims'\]"):
        Trainer(
            tiny_config(dataset_path, tmp_path / "run", *config, "model.uncertainty_dims=informative")
        ).resume_if_possible()


def test_resume_refuses_a_dataset_that_grew(tmp_path: Path) -> None:
    data = write_linear_dataset(tmp_path / "data", segments=12)
    Trainer(tiny_config(data, tmp_path / "run")).save_checkpoint(tmp_path / "run" / "checkpoint.pt")
    meta = TrajectoryDataset.open(data).meta
    with DatasetWriter(data, meta, mode="append") as writer:
        writer.append_segment(np.zeros((80, STATE_DIM)), np.zeros((80, ACTION_DIM)), np.zeros(80, dtype=bool))
    with pytest.raises(ConfigError, match="now holds"):
        Trainer(tiny_config(data, tmp_path / "run")).resume_if_possible()


def test_checkpoint_round_trip_loads_a_ready_model(dataset_path: Path, tmp_path: Path) -> None:
    trainer = Trainer(tiny_config(dataset_path, tmp_path / "run", "truncation.mode=fixed"))
    trainer.fit()
    loaded = load_world_model(tmp_path / "run", "cpu")
    assert loaded.meta.layout == {"position": (0, 2), "velocity": (2, 4)}
    for a, b in zip(trainer.model.state_dict().values(), loaded.model.state_dict().values(), strict=True):
        torch.testing.assert_close(a, b)
    torch.testing.assert_close(loaded.normalizer.state_mean, trainer.normalizer.state_mean)


def test_bad_input_is_named(dataset_path: Path, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="needs a threshold"):
        Trainer(tiny_config(dataset_path, tmp_path / "a", "truncation.mode=adaptive"))
    with pytest.raises(ConfigError, match="unknown key"):
        tiny_config(dataset_path, tmp_path / "a", "optim.learning_rate=1")
    # A checkpoint made for another dataset layout is refused.
    Trainer(tiny_config(dataset_path, tmp_path / "b", "truncation.mode=fixed")).save_checkpoint(
        tmp_path / "other" / "checkpoint.pt"
    )
    other_data = write_linear_dataset(tmp_path / "other_data")
    meta_file = other_data / "meta.json"
    meta_file.write_text(meta_file.read_text().replace('"linear"', '"other_task"'))
    other = Trainer(tiny_config(other_data, tmp_path / "other", "truncation.mode=fixed"))
    with pytest.raises(ConfigError, match="task"):
        other.resume_if_possible()
    # Resuming with a changed config is refused, naming what changed.
    Trainer(tiny_config(dataset_path, tmp_path / "c", "truncation.mode=fixed")).save_checkpoint(
        tmp_path / "c" / "checkpoint.pt"
    )
    with pytest.raises(ConfigError, match=r"optim.lr"):
        Trainer(tiny_config(dataset_path, tmp_path / "c", "truncation.mode=fixed", "optim.lr=0.5")).resume_if_possible()


def test_calibrate_averages_runs_and_feeds_adaptive_training(dataset_path: Path, tmp_path: Path) -> None:
    train_yaml = tmp_path / "train.yaml"
    train_yaml.write_text("truncation:\n  mode: adaptive\n")
    config = CalibrateConfig(
        train_config=str(train_yaml),
        train_overrides=[f"data.path={dataset_path}", *TINY],
        seeds=2,
        anchors=[2, 4],
        output=str(tmp_path / "thresholds.yaml"),
        run_dir=str(tmp_path / "cal"),
    )
    entry = calibrate(config)
    per_run = entry["per_run"]
    assert len(per_run) == 2 and per_run[0] != per_run[1]
    assert entry["thresholds"]["anchor@2"] == pytest.approx((per_run[0]["anchor@2"] + per_run[1]["anchor@2"]) / 2)
    threshold = lookup_threshold(tmp_path / "thresholds.yaml", "ensemble", 4)
    assert threshold == pytest.approx(entry["thresholds"]["anchor@4"])
    adaptive = tiny_config(
        dataset_path,
        tmp_path / "adaptive",
        "truncation.mode=adaptive",
        f"truncation.threshold_file={tmp_path / 'thresholds.yaml'}",
    )
    trainer = Trainer(adaptive)
    assert trainer.schedule.config.threshold == pytest.approx(entry["thresholds"]["anchor@2"])
