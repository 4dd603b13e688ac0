"""The behaviour policy from a real collection's rsl-rl PPO checkpoint, evaluated exactly as an offline policy.

The tiny ANYmal-D collection of ``test_anymal_imagination`` (rsl-rl PPO in MuJoCo, observation normalization on) and
its tiny world-model checkpoint; the actor is checked against rsl-rl's own inference policy on the simulator's own
observations, and its evaluation against the same actor exported as a ``mopo train-policy`` policy.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from rsl_rl.runners import OnPolicyRunner

from envs.collection.collect import CollectConfig
from envs.collection.ppo import rsl_rl_console, runner_config
from envs.sim.make import make_vec_env
from mopo.cli.main import main
from mopo.policy.behaviour_policy import load_behaviour_actor, load_behaviour_policy
from mopo.policy.policy_file import export_policy
from tests.mopo import test_anymal_imagination as shared
from worldmodel.base.config import from_dict
from worldmodel.base.errors import ConfigError

anymal_task = shared.anymal_task
anymal_dataset = shared.anymal_dataset
anymal_windows = shared.anymal_windows
anymal_world_model = shared.anymal_world_model
anymal_checkpoint = shared.anymal_checkpoint

EVALUATE = ["imagination.history=16", "eval.num_starts=4", "eval.horizon=24", "device=cpu", "lambda=0.5"]
"""The evaluation of these tests: the tiny model's 16-row histories, 4 held-out starts, 24 steps, λ = 0.5."""


@pytest.fixture(scope="module")
def ppo_final(anymal_dataset) -> Path:
    return Path(anymal_dataset.path).parent / "ppo_final.pt"


def test_the_actor_is_rsl_rls_own_inference_policy_with_its_normalizer(ppo_final, anymal_task) -> None:
    checkpoint = torch.load(ppo_final, weights_only=True)
    config = from_dict(CollectConfig, checkpoint["infos"]["collect_config"])
    env = make_vec_env(anymal_task, 4, seed=3)
    with rsl_rl_console(None):
        runner = OnPolicyRunner(env, runner_config(config), log_dir=None, device="cpu")
    runner.alg.load(checkpoint, None, strict=True)
    expected_policy = runner.get_inference_policy("cpu")
    policy, metadata = load_behaviour_policy(ppo_final)
    assert metadata["kind"] == "behaviour_policy" and metadata["obs_normalization"]
    assert metadata["observation_dim"] == 48 and metadata["iteration"] == checkpoint["iter"]
    # the collection's empirical normalizer is carried, with the statistics the collection ended with
    mean = checkpoint["actor_state_dict"]["obs_normalizer._mean"]
    assert mean.abs().sum() > 0
    torch.testing.assert_close(policy.obs_normalizer._mean, mean)
    generator = torch.Generator().manual_seed(0)
    for _ in range(3):  # the simulator's own observations (commands, previous action) after a few steps
        observations = env.get_observations()
        with torch.no_grad():
            torch.testing.assert_close(policy(observations["policy"]), expected_policy(observations))
        env.step(torch.randn(4, anymal_task.action_dim, generator=generator))
    env.close()


def test_rsl_rls_own_model_files_read_the_config_from_the_collections_dataset(ppo_final, tmp_path) -> None:
    """``ppo/model_<it>.pt`` records no infos: the collect config comes from ``dataset/meta.json`` one folder up."""
    checkpoint = torch.load(ppo_final, weights_only=True)
    (tmp_path / "ppo").mkdir()
    torch.save({**checkpoint, "infos": None}, tmp_path / "ppo" / "model_1.pt")
    (tmp_path / "dataset").mkdir()
    (tmp_path / "dataset" / "meta.json").write_text((ppo_final.parent / "dataset" / "meta.json").read_text())
    actor, metadata = load_behaviour_actor(tmp_path / "ppo" / "model_1.pt")
    assert "meta.json" in metadata["config_source"]
    expected, _ = load_behaviour_actor(ppo_final)
    for name, tensor in expected.state_dict().items():
        torch.testing.assert_close(actor.state_dict()[name], tensor)
    (tmp_path / "dataset" / "meta.json").unlink()
    with pytest.raises(ConfigError, match="records no collect config"):
        load_behaviour_actor(tmp_path / "ppo" / "model_1.pt")


def test_evaluate_runs_a_collection_checkpoint_as_an_offline_policy(ppo_final, anymal_checkpoint, tmp_path) -> None:
    out = tmp_path / "behaviour.json"
    assert main(["evaluate", f"policy={ppo_final}", f"world_model={anymal_checkpoint}", *EVALUATE, f"out={out}"]) == 0
    report = json.loads(out.read_text())
    assert report["setup"]["policy_metadata"]["kind"] == "behaviour_policy"
    for side, key in (("imagined", "return_mean"), ("imagined", "penalized_return_mean"), ("simulated", "return_mean")):
        assert isinstance(report[side][key], float), (side, key, report[side][key])  # finite: NaN would be null
    assert report["setup"]["penalty_lambda"] == 0.5 and report["setup"]["eval"]["horizon"] == 24
    assert "| imagined |" in out.with_suffix(".md").read_text()

    # The same actor exported as a mopo train-policy policy: the same starts and the same returns.
    actor, metadata = load_behaviour_actor(ppo_final)
    exported = export_policy(actor, tmp_path / "exported", metadata)["jit"]
    offline = tmp_path / "offline.json"
    args = ["evaluate", f"policy={exported}", f"world_model={anymal_checkpoint}", *EVALUATE, f"out={offline}"]
    assert main(args) == 0
    offline_report = json.loads(offline.read_text())
    assert report["setup"]["start_rows"] == offline_report["setup"]["start_rows"]
    for key in ("imagined_return", "imagined_penalized_return", "simulated_return"):
        assert report["per_start"][key] == pytest.approx(offline_report["per_start"][key], rel=1e-5, abs=1e-7), key


def test_refused_checkpoints_are_one_line(ppo_final, ant_dataset, anymal_checkpoint, tmp_path, capsys) -> None:
    checkpoint = torch.load(ppo_final, weights_only=True)
    torch.save({"weights": torch.zeros(3)}, tmp_path / "foreign.pt")
    wider = checkpoint["infos"]["collect_config"] | {"actor": {"hidden_dims": [8]}}
    torch.save({**checkpoint, "infos": {"collect_config": wider}}, tmp_path / "wider.pt")
    ant_checkpoint = Path(ant_dataset.path).parent / "ppo_final.pt"
    cases = {
        tmp_path / "foreign.pt": "not an rsl-rl PPO checkpoint",
        tmp_path / "wider.pt": "do not fit",
        ant_checkpoint: "task 'ant'",  # an rsl-rl checkpoint of another task
    }
    for path, words in cases.items():
        args = ["evaluate", f"policy={path}", f"world_model={anymal_checkpoint}", *EVALUATE, f"out={tmp_path}/x.json"]
        assert main(args) == 2
        lines = capsys.readouterr().err.splitlines()
        assert len(lines) == 1 and str(path) in lines[0] and words in lines[0], lines
