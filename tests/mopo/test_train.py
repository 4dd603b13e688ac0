"""MOPO-PPO training: real rsl-rl PPO in imagination with simulator evaluations, exports, resume, bad input."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch
from onnx.reference import ReferenceEvaluator

from mopo.policy.evaluate import evaluate_policy, load_evaluate_config
from mopo.policy.mopo_config import MopoConfig
from mopo.policy.policy_file import POLICY_METADATA, load_policy
from mopo.policy.train import train_policy
from worldmodel.base.config import load_config
from worldmodel.base.errors import ConfigError
from worldmodel.base.metrics import read_jsonl
from worldmodel.run.train_config import TrainConfig
from worldmodel.training.trainer import Trainer

TINY_WM = [
    "device=cpu",
    "data.history=16",
    "data.forecast=16",
    "data.stride=16",
    "data.constant_dims=passthrough",
    "model.hidden_size=16",
    "model.num_layers=1",
    "model.num_heads=3",
    "model.head_hidden=[16]",
    "truncation.mode=fixed",
    "truncation.fixed_horizon=8",
    "truncation.iterations=3",
    "truncation.warmup_single_iterations=1",
    "truncation.warmup_full_iterations=1",
    "optim.batch_size=8",
    "optim.minibatches_per_iteration=2",
    "log.val_windows=8",
    "log.tensorboard=false",
]


@pytest.fixture(scope="module")
def wm_run(ant_dataset, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A world model trained by the real Trainer on the session's tiny Ant dataset (3 iterations)."""
    run_dir = tmp_path_factory.mktemp("mopo_wm")
    Trainer(load_config(TrainConfig, None, [f"data.path={ant_dataset.path}", f"run_dir={run_dir}", *TINY_WM])).fit()
    return run_dir


def tiny_overrides(wm_run: Path, run_dir: Path, *extra: str) -> list[str]:
    return [
        f"world_model={wm_run}",
        f"run_dir={run_dir}",
        "lambda=0.5",
        "device=cpu",
        "iterations=3",
        "sim_eval_interval=2",
        "sim_eval_starts=3",
        "sim_eval_horizon=12",
        "num_steps_per_env=8",
        "imagination.num_envs=8",
        "imagination.episode_length=12",
        "imagination.history=16",
        "actor.hidden_dims=[16]",
        "critic.hidden_dims=[16]",
        "ppo.num_learning_epochs=1",
        "ppo.num_mini_batches=2",
        *extra,
    ]


@pytest.fixture(scope="module")
def trained(wm_run: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict, list[dict]]:
    run_dir = tmp_path_factory.mktemp("mopo_policy") / "run"
    updates: list[dict] = []
    summary = train_policy(load_config(MopoConfig, None, tiny_overrides(wm_run, run_dir)), progress=updates.append)
    return run_dir, summary, updates


def test_run_writes_metrics_with_imagined_and_sim_returns(trained) -> None:
    run_dir, summary, updates = trained
    assert summary["iterations"] == 3 and summary["penalty_lambda"] == 0.5
    rows = read_jsonl(run_dir / "metrics.jsonl")
    iteration_rows = [row for row in rows if "imagination/episode_raw_return" in row]
    sim_rows = [row for row in rows if "sim/return" in row]
    assert [row["step"] for row in iteration_rows] == [1, 2, 3]
    assert [row["step"] for row in sim_rows] == [2, 3]  # every K = 2 iterations and at the end
    for row in iteration_rows:
        assert {"policy/loss_surrogate", "policy/learning_rate", "policy/action_std"} <= set(row)
        assert any(key.startswith("imagination/") and "uncertainty" in key for key in row)  # the env's u, any name
    for row in sim_rows:
        assert np.isfinite(row["sim/return"]) and np.isfinite(row["sim/imagined_return"])
        assert row["sim/gap"] == pytest.approx(row["sim/imagined_return"] - row["sim/return"], abs=1e-4)
    assert [update["iteration"] for update in updates if "sim/return" in update] == [2, 3]
    timing_rows = [row for row in rows if "policy/collection_time_s" in row]
    assert [row["step"] for row in timing_rows] == [1, 2, 3]
    assert all(row["policy/collection_time_s"] > 0 and row["policy/update_time_s"] > 0 for row in timing_rows)
    report = json.loads((run_dir / "sim_eval" / "iteration_000002.json").read_text())
    assert report["setup"]["penalty_lambda"] == 0.5 and report["setup"]["uncertainty"] == "disagreement"
    run = json.loads((run_dir / "run.json").read_text())
    assert run["penalty_lambda"] == 0.5 and run["config"]["imagination"]["penalty_lambda"] == 0.5
    assert list((run_dir / "rsl_rl").glob("events.out.tfevents.*")) and list(run_dir.glob("events.out.tfevents.*"))


def test_checkpoint_and_exports(trained, task) -> None:
    run_dir, summary, _ = trained
    checkpoint = torch.load(run_dir / "checkpoint.pt", weights_only=True)
    assert checkpoint["infos"]["completed_iterations"] == 3
    assert checkpoint["infos"]["mopo"]["penalty_lambda"] == 0.5
    assert checkpoint["infos"]["mopo"]["uncertainty"] == "disagreement"
    policy, metadata = load_policy(run_dir)
    assert metadata["penalty_lambda"] == 0.5 and metadata["iterations"] == 3
    # the export is the offline-selected candidate, one of the evaluation points K = 2 and the last
    assert metadata["selected_iteration"] == summary["selection"]["selected_iteration"] in (2, 3)
    assert sorted(path.name for path in (run_dir / "candidates").iterdir()) == [
        "iteration_000002.pt",
        "iteration_000003.pt",
    ]
    obs = torch.randn(7, task.observation_dim)
    actions = policy(obs)
    assert actions.shape == (7, task.action_dim)

    model = onnx.load(summary["exports"]["onnx"])
    onnx.checker.check_model(model)
    batch_dim = model.graph.input[0].type.tensor_type.shape.dim[0]
    assert batch_dim.dim_param and not batch_dim.dim_value  # symbolic batch
    props = {prop.key: prop.value for prop in model.metadata_props}
    assert props["penalty_lambda"] == "0.5" and props["uncertainty"] == "disagreement" and POLICY_METADATA in props
    runtime = ReferenceEvaluator(model)
    for batch in (1, 7):
        (out,) = runtime.run(None, {"obs": obs[:batch].numpy()})
        assert out.shape == (batch, task.action_dim)
        np.testing.assert_allclose(out, actions[:batch].detach().numpy(), rtol=1e-4, atol=1e-5)


def test_resume_continues_from_the_checkpoint(trained, wm_run: Path, tmp_path: Path) -> None:
    run_dir, _, _ = trained
    copy = tmp_path / "run"
    shutil.copytree(run_dir, copy)
    saved = torch.load(copy / "checkpoint.pt", weights_only=True)
    with pytest.raises(ConfigError, match="cannot resume"):
        train_policy(load_config(MopoConfig, None, tiny_overrides(wm_run, copy, "iterations=4", "lambda=2")))
    summary = train_policy(load_config(MopoConfig, None, tiny_overrides(wm_run, copy, "iterations=4")))
    assert summary["iterations"] == 4
    steps = [row["step"] for row in read_jsonl(copy / "metrics.jsonl") if "imagination/episode_raw_return" in row]
    assert steps == [1, 2, 3, 4]
    resumed = torch.load(copy / "checkpoint.pt", weights_only=True)
    assert resumed["infos"]["completed_iterations"] == 4
    # the resumed run started from the saved weights (the optimizer state was restored with them)
    assert resumed["optimizer_state_dict"]["state"][0]["step"] > saved["optimizer_state_dict"]["state"][0]["step"]


def test_evaluate_a_trained_run(trained) -> None:
    run_dir, _, _ = trained
    config = load_evaluate_config(None, [f"policy={run_dir}", "device=cpu", "eval.num_starts=3", "eval.horizon=8"])
    assert config.imagination.penalty_lambda == 0.5 and config.imagination.history == 16  # from the run
    report = evaluate_policy(config)
    assert Path(report["out"]) == run_dir / "evaluation.json"
    written = json.loads((run_dir / "evaluation.json").read_text())
    assert written["setup"]["policy_metadata"]["penalty_lambda"] == 0.5
    assert np.isfinite(written["gap"]["return"])
    # An exported policy file alone finds its world model and imagination settings in its own metadata.
    from_file = load_evaluate_config(None, [f"policy={run_dir / 'exported' / 'policy.pt'}", "device=cpu"])
    assert from_file.world_model == config.world_model and from_file.imagination == config.imagination


def test_bad_input(wm_run: Path, tmp_path: Path, trained) -> None:
    with pytest.raises(ConfigError, match="world_model is empty"):
        train_policy(load_config(MopoConfig, None, [f"run_dir={tmp_path / 'a'}"]))
    with pytest.raises(ConfigError, match=r"missing.*does not exist"):
        train_policy(load_config(MopoConfig, None, tiny_overrides(tmp_path / "missing", tmp_path / "b")))
    with pytest.raises(ConfigError, match=r"imagination\.penalty_lambda must be a finite number >= 0, got -1"):
        load_config(MopoConfig, None, tiny_overrides(wm_run, tmp_path / "c", "lambda=-1"))
    with pytest.raises(ConfigError, match=r"imagination\.penalty_lambda must be a finite number >= 0, got -0\.1"):
        load_config(MopoConfig, None, ["imagination.penalty_lambda=-0.1"])
    with pytest.raises(ConfigError, match="unknown key"):
        load_config(MopoConfig, None, ["lamda=1"])
    with pytest.raises(FileExistsError, match="resume=true"):
        train_policy(load_config(MopoConfig, None, tiny_overrides(wm_run, trained[0], "resume=false")))
