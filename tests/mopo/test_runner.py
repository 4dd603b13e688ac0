"""MopoRunner: real rsl-rl PPO in a tiny imagined env; its hooks fire where they should and nothing is patched."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch
from rsl_rl.runners import OnPolicyRunner

from envs.collection.collect import CollectConfig
from envs.collection.ppo import runner_config
from mopo.policy.runner import MOPO_PPO, MopoPPO, MopoRunner, RunnerHooks, UpdateRecord
from tests.reliability.test_untrusted_files import write_code_running
from worldmodel.base.errors import NonFiniteTrainingError, UnsafeFileError
from worldmodel.base.metrics import JsonlWriter, MetricLogger, read_jsonl


def tiny_train_config(algorithm: str = MOPO_PPO) -> dict:
    config = CollectConfig(num_envs=8, iterations=5, num_steps_per_env=4, tensorboard=False)
    config.actor.hidden_dims = [16]
    config.critic.hidden_dims = [16]
    config.ppo.num_learning_epochs = 1
    config.ppo.num_mini_batches = 2
    return runner_config(config, algorithm=algorithm)


class Recorder:
    """The hooks' other ends: counts rollouts and checkpoints, records evaluations and progress."""

    def __init__(self) -> None:
        self.rollouts = 0
        self.checkpoints = 0
        self.evaluations: list[int] = []
        self.progress: list[dict] = []

    def resume_state(self) -> dict[str, int]:
        self.checkpoints += 1
        return {"checkpoints": self.checkpoints}

    def rollout_metrics(self) -> dict[str, float]:
        self.rollouts += 1
        return {"rollout/index": float(self.rollouts)}

    def evaluate(self, runner: OnPolicyRunner, iteration: int) -> dict[str, float]:
        assert isinstance(runner, MopoRunner) and runner.iterations_done == iteration
        self.evaluations.append(iteration)
        return {"sim/iteration": float(iteration)}


def train(runner: MopoRunner, total: int, folder: Path, recorder: Recorder) -> None:
    with MetricLogger([JsonlWriter(folder / "metrics.jsonl")]) as logger:
        hooks = RunnerHooks(
            logger=logger,
            rollout_metrics=recorder.rollout_metrics,
            evaluate=recorder.evaluate,
            eval_interval=2,
            checkpoint=folder / "checkpoint.pt",
            checkpoint_infos={"note": "tiny"},
            resume_state=recorder.resume_state,
            progress=recorder.progress.append,
        )
        runner.train(total, hooks)


def test_hooks_fire_every_iteration_and_every_k(make_env, tmp_path: Path) -> None:
    torch.manual_seed(0)
    runner = MopoRunner(make_env(episode_length=12), tiny_train_config(), log_dir=None, device="cpu")
    recorder = Recorder()
    train(runner, 5, tmp_path, recorder)

    assert recorder.evaluations == [2, 4, 5]  # every K = 2 and after the last
    assert recorder.rollouts == 5
    rows = read_jsonl(tmp_path / "metrics.jsonl")
    iteration_rows = [row for row in rows if "policy/learning_rate" in row]
    assert [row["step"] for row in iteration_rows] == [1, 2, 3, 4, 5]
    assert [row["rollout/index"] for row in iteration_rows] == [1, 2, 3, 4, 5]
    for row in iteration_rows:
        assert {"policy/loss_value", "policy/loss_surrogate", "policy/loss_entropy", "policy/action_std"} <= set(row)
        assert row["policy/collection_time_s"] > 0 and row["policy/update_time_s"] > 0
    assert iteration_rows[-1]["policy/learning_rate"] == runner.alg.learning_rate
    storage = runner.alg.storage  # the last rollout's targets and values, as the update used them
    explained = 1 - (storage.returns - storage.values).var() / storage.returns.var()
    assert iteration_rows[-1]["policy/explained_variance"] == pytest.approx(float(explained), rel=1e-6)
    sim_rows = [row for row in rows if "sim/iteration" in row]
    assert [(row["step"], row["sim/iteration"]) for row in sim_rows] == [(2, 2.0), (4, 4.0), (5, 5.0)]
    assert [update["iteration"] for update in recorder.progress] == [1, 2, 2, 3, 4, 4, 5, 5]
    assert all(update["total"] == 5 for update in recorder.progress)
    infos = torch.load(tmp_path / "checkpoint.pt", weights_only=True)["infos"]
    assert infos == {"completed_iterations": 5, "note": "tiny", "resume": {"checkpoints": 3}}  # taken at each one


def test_resume_continues_the_count_and_rsl_rls_iteration_index(make_env, tmp_path: Path) -> None:
    torch.manual_seed(0)
    first = MopoRunner(make_env(episode_length=12), tiny_train_config(), log_dir=None, device="cpu")
    train(first, 3, tmp_path, Recorder())
    resumed = MopoRunner(make_env(episode_length=12), tiny_train_config(), log_dir=None, device="cpu")
    assert resumed.resume(torch.load(tmp_path / "checkpoint.pt", weights_only=True))["completed_iterations"] == 3
    recorder = Recorder()
    train(resumed, 5, tmp_path, recorder)
    assert recorder.evaluations == [5]  # K = 2 counted from the resume point
    steps = [row["step"] for row in read_jsonl(tmp_path / "metrics.jsonl") if "policy/learning_rate" in row]
    assert steps == [1, 2, 3, 4, 5]
    # rsl-rl ran indices 3 and 4 after the resume on either major (5.x and 6.x count from the checkpoint differently)
    assert resumed.current_learning_iteration == 4
    for name, tensor in first.alg.save()["actor_state_dict"].items():
        assert not torch.equal(tensor, resumed.alg.save()["actor_state_dict"][name])  # two more updates moved it


def test_rsl_rls_load_reads_the_file_weights_only(make_env, tmp_path: Path) -> None:
    torch.manual_seed(0)
    first = MopoRunner(make_env(episode_length=12), tiny_train_config(), log_dir=None, device="cpu")
    train(first, 2, tmp_path, Recorder())
    fresh = MopoRunner(make_env(episode_length=12), tiny_train_config(), log_dir=None, device="cpu")
    infos = fresh.load(str(tmp_path / "checkpoint.pt"))
    assert infos == {"completed_iterations": 2, "note": "tiny", "resume": {"checkpoints": 1}}
    for name, tensor in first.alg.save()["actor_state_dict"].items():
        assert torch.equal(tensor, fresh.alg.save()["actor_state_dict"][name])
    saved = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    planted = write_code_running(tmp_path / "planted.pt", tmp_path / "ran", saved)
    with pytest.raises(UnsafeFileError, match=r"planted\.pt holds code"):
        fresh.load(str(planted))
    assert not (tmp_path / "ran").exists()


def test_no_rsl_rl_attribute_or_method_is_replaced(make_env, tmp_path: Path) -> None:
    runner = MopoRunner(make_env(episode_length=12), tiny_train_config(), log_dir=str(tmp_path / "rsl"), device="cpu")
    parts = {name: getattr(runner, name) for name in ("alg", "logger", "env", "cfg")}
    train(runner, 2, tmp_path, Recorder())
    assert all(getattr(runner, name) is part for name, part in parts.items())
    for obj in (runner, runner.alg, runner.logger):
        shadowed = [name for name, value in vars(obj).items() if callable(value) and hasattr(type(obj), name)]
        assert shadowed == [], f"{type(obj).__name__} instance attributes shadow methods: {shadowed}"
    assert type(runner.alg) is MopoPPO and runner.alg.update.__func__ is MopoPPO.update
    assert type(runner.logger).log.__module__ == "rsl_rl.utils.logger"
    plain = OnPolicyRunner(make_env(episode_length=12), tiny_train_config("PPO"), log_dir=None, device="cpu")
    added = {"iterations_done", "_hooks", "_summary", "_start", "_first", "_total"}
    assert set(vars(runner)) - set(vars(plain)) == added  # ours only add names rsl-rl does not use
    added_alg = {"update_listeners", "_rollout_start", "_collection_end", "_explained_variance"}
    assert set(vars(runner.alg)) - set(vars(plain.alg)) == added_alg


def test_refuses_a_config_without_mopo_ppo(make_env) -> None:
    with pytest.raises(ValueError, match=r"algorithm\.class_name is 'PPO'; pass runner_config"):
        MopoRunner(make_env(episode_length=12), tiny_train_config("PPO"), log_dir=None, device="cpu")


def test_a_diverging_policy_stops_before_its_checkpoint(make_env, tmp_path: Path) -> None:
    torch.manual_seed(0)
    runner = MopoRunner(make_env(episode_length=12), tiny_train_config(), log_dir=None, device="cpu")
    train(runner, 2, tmp_path, Recorder())  # a good checkpoint after iteration 2
    good = torch.load(tmp_path / "checkpoint.pt", weights_only=True)

    def diverge(record: UpdateRecord) -> None:  # runs first after iteration 3's update: it left a NaN weight
        if runner.iterations_done == 2:
            with torch.no_grad():
                next(runner.alg.actor.parameters()).view(-1)[0] = math.nan

    runner.alg.update_listeners.insert(0, diverge)
    with pytest.raises(NonFiniteTrainingError, match=r"PPO diverged at iteration 3: non-finite parameters actor\."):
        train(runner, 5, tmp_path, Recorder())
    kept = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    assert kept["infos"]["completed_iterations"] == 2
    for name, tensor in good["actor_state_dict"].items():
        assert torch.equal(kept["actor_state_dict"][name], tensor)
    steps = [row["step"] for row in read_jsonl(tmp_path / "metrics.jsonl") if "policy/learning_rate" in row]
    assert steps == [1, 2]  # iteration 3 is not logged
    with pytest.raises(NonFiniteTrainingError, match="not written"):
        runner.save(str(tmp_path / "other.pt"))
    assert not (tmp_path / "other.pt").exists()
    # going on from the NaN weights, acting fails (torch's Normal refuses a NaN std): named the same way
    with pytest.raises(NonFiniteTrainingError, match=r"PPO diverged at iteration 3: non-finite parameters actor\."):
        train(runner, 5, tmp_path, Recorder())
