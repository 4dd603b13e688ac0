"""examples/ppo_gymnasium.py: the same PPO loop on a real gymnasium env (every autoreset mode) and on the
imagination of a world model trained by the real Trainer; a hand-computed GAE."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import pytest
import torch

from worldmodel.base.config import load_config
from worldmodel.run.train_config import TrainConfig
from worldmodel.training.trainer import Trainer

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "ppo_gymnasium.py"
IMAGINATION_OPTIONS = (
    "--num-envs 8 --horizon 6 --history 16 --total-timesteps 384 --num-steps 24 --update-epochs 2 "
    "--num-minibatches 2 --hidden 16 --penalty-lambda 0.5"
)
LOSSES = ("policy_loss", "value_loss", "entropy", "approx_kl", "clipfrac", "explained_variance")


def load_example():
    """The example script as a module (examples/ is a folder of scripts, not a package)."""
    spec = importlib.util.spec_from_file_location("ppo_gymnasium", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while building Args
    spec.loader.exec_module(module)
    return module


ppo = load_example()


def check_finite(summary: dict) -> None:
    for update in summary["updates"]:
        assert all(math.isfinite(update[name]) for name in LOSSES), update


@pytest.mark.parametrize("mode", ["NextStep", "SameStep", "Disabled"])
def test_pendulum(mode: str) -> None:
    """4 Pendulum-v1 envs, 2 rollouts of 128 steps: every env ends one 200-step episode (a time-out)."""
    args = ppo.parse_args(
        "--num-envs 4 --total-timesteps 1024 --num-steps 128 --update-epochs 2 --num-minibatches 4 --hidden 16 "
        f"--autoreset-mode {mode}".split()
    )
    summary = ppo.train(args)
    assert len(summary["updates"]) == 2
    assert summary["episode_lengths"] == [200] * 4  # RecordEpisodeStatistics over the loop's handling of the end
    assert all(-16.3 * 200 <= r <= 0 for r in summary["episode_returns"])  # Pendulum's reward is in [-16.27, 0]
    # NEXT_STEP: each episode end is followed by one reset-only step, left out of the losses.
    assert summary["skipped_steps"] == (4 if mode == "NextStep" else 0)
    assert summary["updates"][1]["steps"] == 4 * 128 - summary["skipped_steps"]
    check_finite(summary)


@pytest.fixture(scope="module")
def wm_run(ant_dataset, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny world model trained by the real Trainer on the tiny Ant dataset (2 iterations)."""
    run_dir = tmp_path_factory.mktemp("example_wm")
    overrides = [
        *(f"data.path={ant_dataset.path}", f"run_dir={run_dir}", "device=cpu", "data.constant_dims=passthrough"),
        *("data.history=16", "data.forecast=8", "data.stride=16", "model.hidden_size=16", "model.num_layers=1"),
        *("model.num_heads=2", "model.head_hidden=[16]", "truncation.mode=fixed", "truncation.fixed_horizon=8"),
        *("truncation.iterations=2", "truncation.warmup_single_iterations=1", "truncation.warmup_full_iterations=1"),
        *("optim.batch_size=8", "optim.minibatches_per_iteration=1", "log.val_windows=8", "log.tensorboard=false"),
    ]
    Trainer(load_config(TrainConfig, None, overrides)).fit()
    return run_dir


def test_imagination(wm_run: Path) -> None:
    """The same loop, only ``--env imagination --world-model`` changed: 8 imagined envs, horizon 6."""
    args = ppo.parse_args(["--env", "imagination", "--world-model", str(wm_run), *IMAGINATION_OPTIONS.split()])
    summary = ppo.train(args)
    assert len(summary["updates"]) == 2
    assert len(summary["episode_lengths"]) >= 8 and all(1 <= n <= 6 for n in summary["episode_lengths"])
    assert summary["skipped_steps"] >= 8  # NEXT_STEP (the adapter's default): reset-only steps left out
    check_finite(summary)


def test_imagination_needs_a_world_model() -> None:
    with pytest.raises(SystemExit, match="--world-model"):
        ppo.make_env(ppo.parse_args(["--env", "imagination"]))


def test_advantages_by_hand() -> None:
    """One env, 3 steps: a truncation after step 0 (bootstrapped, trace cut), a termination at step 2."""
    gamma, lam = 0.5, 0.5
    rewards = torch.tensor([[1.0], [2.0], [3.0]])
    values = torch.tensor([[10.0], [20.0], [30.0]])
    next_values = torch.tensor([[4.0], [30.0], [99.0]])  # step 0: V(terminal obs); step 2: ignored (terminated)
    terminated = torch.tensor([[False], [False], [True]])
    ended = torch.tensor([[True], [False], [True]])
    result = ppo.advantages(rewards, values, next_values, terminated, ended, gamma, lam)
    a2 = 3.0 - 30.0
    a1 = (2.0 + 0.5 * 30.0 - 20.0) + 0.25 * a2
    a0 = 1.0 + 0.5 * 4.0 - 10.0  # the trace stops at the truncation
    torch.testing.assert_close(result, torch.tensor([[a0], [a1], [a2]]))
