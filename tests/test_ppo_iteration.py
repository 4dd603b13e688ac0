"""The MOPO-PPO iteration benchmark (``benchmarks/ppo_iteration.py``) at tiny sizes on the CPU: both loops, MOPO-PPO
in a world model and rsl-rl's PPO on the batched MuJoCo ANYmal-D simulator, print every part of the split, none
negative, summing to the iteration."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from envs.collection.collect import CollectConfig, collect
from tests.mopo.test_train import TINY_WM as TRAIN_TINY_WM
from worldmodel.base.config import load_config
from worldmodel.run.train_config import TrainConfig
from worldmodel.training.trainer import Trainer

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from gpu_suite import parse_tables  # noqa: E402  # benchmarks/ is a folder of scripts, not a package

PARTS = ["env step", "policy inference", "rollout storage", "other collection", "PPO update", "logging/other"]
TINY_WM = [  # tests/mopo/test_train.py's tiny model, cut to the shortest windows and one iteration of each phase
    *TRAIN_TINY_WM,
    "data.history=4",
    "data.forecast=4",
    "data.stride=4",
    "model.num_heads=2",
    "truncation.fixed_horizon=4",
    "truncation.iterations=1",
    "truncation.warmup_full_iterations=0",
    "optim.minibatches_per_iteration=1",
]


@pytest.fixture(scope="module")
def anymal_wm(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 16-wide ANYmal-D world model trained two iterations on 8 envs x 2 PPO iterations x 64 simulator steps."""
    out = tmp_path_factory.mktemp("anymal_collect")
    collected = collect(
        CollectConfig(task="anymal", num_envs=8, iterations=2, num_steps_per_env=64, tensorboard=False, seed=1), out
    )
    run_dir = tmp_path_factory.mktemp("anymal_wm")
    Trainer(load_config(TrainConfig, None, [f"data.path={collected['dataset']}", f"run_dir={run_dir}", *TINY_WM])).fit()
    return run_dir


def seconds_and_share(cell: str) -> tuple[float, float]:
    """``0.012 (34.5%)`` -> (0.012, 34.5)."""
    seconds, share = cell.split(" (")
    return float(seconds), float(share.rstrip("%)"))


def test_the_split_covers_the_iteration_for_both_loops(anymal_wm: Path) -> None:
    command = [sys.executable, "benchmarks/ppo_iteration.py", "--config", "configs/anymal/mopo.yaml"]
    command += ["--world-model", str(anymal_wm), "--sizes", "8", "--iterations", "3", "--steps", "4", "--threads", "1"]
    path = os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])  # this checkout's packages, not an install's
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": path}
    done = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stdout + done.stderr
    rows = parse_tables(done.stdout)
    assert [(row["env"], row["N"], row["steps/env"]) for row in rows] == [
        ("imagination", "8", "4"),
        ("simulator", "8", "4"),
    ]
    for row in rows:
        parts = [seconds_and_share(row[f"{part} [s (%)]"]) for part in PARTS]
        assert all(seconds >= 0 and share >= 0 for seconds, share in parts), row
        assert parts[0][0] > 0 and parts[4][0] > 0, row  # the env stepped and PPO updated inside the iteration
        # the parts sum to the iteration by construction; what is left is the printed rounding: 6 seconds to
        # 0.0005 each plus the iteration's own, 6 shares to 0.05 % each
        iteration = float(row["iteration [s]"])
        assert sum(seconds for seconds, _ in parts) == pytest.approx(iteration, abs=7 * 0.0005), row
        assert sum(share for _, share in parts) == pytest.approx(100, abs=6 * 0.05), row
        outside = sum(parts[i][1] for i in (2, 3, 5))  # rollout storage, other collection, logging/other
        assert float(row["outside step, inference, update [%]"]) == pytest.approx(outside, abs=4 * 0.05), row
        # N x steps / the unrounded iteration: the printed iteration's rounding, and the rate's own to an integer
        steps_per_second = float(row["env-steps/s, whole iteration"].replace(",", ""))
        assert steps_per_second == pytest.approx(8 * 4 / iteration, rel=0.0005 / iteration + 0.01), row
