"""A real ``mopo train-policy`` and a real ``mopo sweep`` killed with SIGKILL and rerun: nothing committed lost, every
iteration logged once, finished cells not retrained, and the numbers of an uninterrupted run.

What a resume promises (mopo/policy/train.py): a run killed before its first checkpoint restarts from scratch; a run
resumed from a checkpoint at iteration k keeps everything up to k as the uninterrupted run wrote it and, with the
imagined envs and the generators the checkpoint carries, continues as the uninterrupted run did. Either way it ends bit
equal to the uninterrupted run.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import torch

from envs.collection.collect import CollectConfig, collect
from mopo.cli.main import main
from mopo.experiments.sweep import cell_name, load_sweep_config, run_sweep
from mopo.policy.mopo_config import MopoConfig
from mopo.policy.train import train_policy
from tests.mopo.test_train import TINY_WM, tiny_overrides
from worldmodel.base.config import load_config
from worldmodel.base.metrics import read_jsonl
from worldmodel.run.train_config import TrainConfig
from worldmodel.training.trainer import Trainer

ROOT = Path(__file__).resolve().parents[2]
ITERATIONS = 4
INTERVAL = 2  # a checkpoint (with a simulator evaluation and a scored candidate) at iterations 2 and 4
# One torch thread makes the subprocesses and this process compute bit for bit alike; no TensorBoard keeps it quick.
POLICY = [
    f"iterations={ITERATIONS}",
    f"sim_eval_interval={INTERVAL}",
    "selection_starts=3",
    "tensorboard=false",
    "torch_threads=1",
]
TIMEOUT = 120.0  # seconds a subprocess may take to reach a kill point on a loaded machine (imports alone take ~8 s)


@pytest.fixture(scope="module")
def wm_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny world model (tests/mopo/test_train.py's) on a tiny real Ant collection."""
    config = CollectConfig(num_envs=4, iterations=2, num_steps_per_env=64, max_segment_length=48, tensorboard=False)
    data = collect(config, tmp_path_factory.mktemp("collect"))["dataset"]
    run_dir = tmp_path_factory.mktemp("wm")
    Trainer(load_config(TrainConfig, None, [f"data.path={data}", f"run_dir={run_dir}", *TINY_WM])).fit()
    return run_dir


def policy_overrides(wm_run: Path, run_dir: Path, *extra: str) -> list[str]:
    return [*tiny_overrides(wm_run, run_dir), *POLICY, *extra]


@pytest.fixture(scope="module")
def uninterrupted(wm_run: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    run_dir = tmp_path_factory.mktemp("straight") / "run"
    train_policy(load_config(MopoConfig, None, policy_overrides(wm_run, run_dir)))
    return run_dir


def start(command: str, overrides: list[str], log: Path) -> subprocess.Popen[bytes]:
    """``mopo <command>`` in a subprocess; its output goes to ``log`` (a pipe nobody reads could fill and block it)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    with log.open("wb") as out:
        return subprocess.Popen(
            [sys.executable, "-m", "mopo.cli.main", command, *overrides], cwd=ROOT, env=env, stdout=out, stderr=out
        )


def kill_when(process: subprocess.Popen[bytes], ready: Callable[[], bool], what: str, log: Path) -> None:
    """Polls ``ready`` every 5 ms, then SIGKILLs the process (no handler runs, its folder lock dies with it)."""
    deadline = time.monotonic() + TIMEOUT
    try:
        while not ready():
            if process.poll() is not None:
                pytest.fail(
                    f"the subprocess ended (exit {process.returncode}) before {what}: {log.read_text()[-2000:]}"
                )
            if time.monotonic() > deadline:
                pytest.fail(f"no {what} after {TIMEOUT} s: {log.read_text()[-2000:]}")
            time.sleep(0.005)
        os.kill(process.pid, signal.SIGKILL)
        assert process.wait(timeout=30) == -signal.SIGKILL
    finally:
        if process.poll() is None:
            process.kill()
            process.wait(timeout=30)


def iteration_steps(run_dir: Path) -> list[int]:
    """The step of every per-iteration row (evaluation rows share the step of their iteration)."""
    return [row["step"] for row in read_jsonl(run_dir / "metrics.jsonl") if "policy/loss_surrogate" in row]


def has_row(run_dir: Path) -> bool:
    return (run_dir / "metrics.jsonl").exists() and len(iteration_steps(run_dir)) >= 1


def numbers(run_dir: Path) -> list[dict[str, Any]]:
    """The metric rows without the wall-clock timings (the only values that differ between identical runs)."""
    return [{k: v for k, v in row.items() if "time_s" not in k} for row in read_jsonl(run_dir / "metrics.jsonl")]


def tensors(value: Any, prefix: str = "") -> dict[str, torch.Tensor]:
    """Every tensor of a (nested) checkpoint dict, by its dotted path."""
    if isinstance(value, torch.Tensor):
        return {prefix: value}
    if isinstance(value, dict):
        return {k: v for key, item in value.items() for k, v in tensors(item, f"{prefix}.{key}").items()}
    return {}


def assert_same_state(left: Path, right: Path) -> None:
    """The two files' tensors are bit equal (same seed, same ops, one thread); ``infos`` holds the run folder."""
    first, second = (
        tensors({k: v for k, v in torch.load(path, weights_only=True).items() if k != "infos"})
        for path in (left, right)
    )
    assert first.keys() == second.keys() and first
    for name, value in first.items():
        torch.testing.assert_close(second[name], value, rtol=0, atol=0, msg=lambda m, name=name: f"{name}: {m}")


def assert_complete(run_dir: Path) -> None:
    assert iteration_steps(run_dir) == list(range(1, ITERATIONS + 1))  # each iteration exactly once
    checkpoint = torch.load(run_dir / "checkpoint.pt", weights_only=True)
    assert checkpoint["infos"]["completed_iterations"] == ITERATIONS
    assert sorted(p.name for p in (run_dir / "candidates").iterdir()) == ["iteration_000002.pt", "iteration_000004.pt"]
    assert sorted(p.name for p in (run_dir / "exported").iterdir()) == ["policy.json", "policy.onnx", "policy.pt"]


def test_train_policy_killed_before_its_first_checkpoint_restarts_to_the_same_numbers(
    wm_run: Path, uninterrupted: Path, tmp_path: Path
) -> None:
    run_dir, log = tmp_path / "run", tmp_path / "log.txt"
    process = start("train-policy", policy_overrides(wm_run, run_dir), log)
    kill_when(process, lambda: has_row(run_dir), "first iteration row", log)
    assert not (run_dir / "checkpoint.pt").exists(), "killed too late: iteration 2 (the first checkpoint) was done"

    assert main(["train-policy", *policy_overrides(wm_run, run_dir)]) == 0
    assert_complete(run_dir)
    assert numbers(run_dir) == numbers(uninterrupted)  # the killed run's rows were dropped, not kept beside new ones
    assert_same_state(uninterrupted / "checkpoint.pt", run_dir / "checkpoint.pt")
    for name in ("candidates/iteration_000002.pt", "candidates/iteration_000004.pt"):
        assert_same_state(uninterrupted / name, run_dir / name)


def test_train_policy_killed_after_a_checkpoint_keeps_it_and_ends_as_an_uninterrupted_run(
    wm_run: Path, uninterrupted: Path, tmp_path: Path
) -> None:
    run_dir, log = tmp_path / "run", tmp_path / "log.txt"
    process = start("train-policy", policy_overrides(wm_run, run_dir), log)
    kill_when(process, lambda: (run_dir / "checkpoint.pt").exists(), "checkpoint", log)
    done = torch.load(run_dir / "checkpoint.pt", weights_only=True)["infos"]["completed_iterations"]
    assert done == INTERVAL, f"killed too late: the checkpoint holds {done} iterations, not {INTERVAL}"
    candidate = f"candidates/iteration_{INTERVAL:06d}.pt"
    committed = (run_dir / candidate).read_bytes()
    # What a run killed later could leave: a report of an iteration past the checkpoint (with another
    # sim_eval_interval) and a half-written temporary; the rerun removes both.
    (run_dir / "sim_eval" / "iteration_000003.json").write_text("{}")
    (run_dir / ".checkpoint.pt.deadbeef.tmp").write_bytes(b"half")

    assert main(["train-policy", *policy_overrides(wm_run, run_dir)]) == 0
    assert_complete(run_dir)
    reports = sorted(p.name for p in (run_dir / "sim_eval").iterdir())
    assert reports == ["iteration_000002.json", "iteration_000004.json"]
    assert not list(run_dir.glob(".*.tmp"))
    assert (run_dir / candidate).read_bytes() == committed  # kept, not redone
    # Past the checkpoint too: the imagined envs and the generators came back with it.
    assert numbers(run_dir) == numbers(uninterrupted)
    assert_same_state(uninterrupted / "checkpoint.pt", run_dir / "checkpoint.pt")
    for name in ("candidates/iteration_000002.pt", "candidates/iteration_000004.pt"):
        assert_same_state(uninterrupted / name, run_dir / name)


EVENTS = [  # the reference's training events (configs/anymal/mopo_imagination_reference.yaml), at the tiny scale
    "imagination.events.command_resampling_steps=[3,5]",
    "imagination.events.push_interval_steps=[2,4]",
    "imagination.events.push_velocity=0.5",
    "imagination.events.observation_noise=1.0",
]


@pytest.fixture(scope="module")
def anymal_wm_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The tiny world model on a tiny real ANYmal-D collection (commands to resample, push dims, observation noise)."""
    config = CollectConfig(
        task="anymal", num_envs=4, iterations=2, num_steps_per_env=64, max_segment_length=48, tensorboard=False
    )
    data = collect(config, tmp_path_factory.mktemp("anymal_collect"))["dataset"]
    run_dir = tmp_path_factory.mktemp("anymal_wm")
    Trainer(load_config(TrainConfig, None, [f"data.path={data}", f"run_dir={run_dir}", *TINY_WM])).fit()
    return run_dir


def test_train_policy_with_imagination_events_killed_after_a_checkpoint_ends_as_an_uninterrupted_run(
    anymal_wm_run: Path, tmp_path: Path
) -> None:
    """With commands resampled, pushes and observation noise on, the events' countdowns, their generator and the
    last (noisy) observation come back with the checkpoint: the resumed run ends bit equal to the uninterrupted."""
    straight = tmp_path / "straight" / "run"
    train_policy(load_config(MopoConfig, None, policy_overrides(anymal_wm_run, straight, *EVENTS)))
    saved = torch.load(straight / "checkpoint.pt", weights_only=True)["infos"]["resume"]["imagination"]
    assert saved["events"]["command_left"].min() >= 1 and saved["observation"] is not None
    assert (
        json.loads((straight / "run.json").read_text())["config"]["imagination"]["events"]["observation_noise"] == 1.0
    )

    run_dir, log = tmp_path / "run", tmp_path / "log.txt"
    process = start("train-policy", policy_overrides(anymal_wm_run, run_dir, *EVENTS), log)
    kill_when(process, lambda: (run_dir / "checkpoint.pt").exists(), "checkpoint", log)
    done = torch.load(run_dir / "checkpoint.pt", weights_only=True)["infos"]["completed_iterations"]
    assert done == INTERVAL, f"killed too late: the checkpoint holds {done} iterations, not {INTERVAL}"

    assert main(["train-policy", *policy_overrides(anymal_wm_run, run_dir, *EVENTS)]) == 0
    assert_complete(run_dir)
    assert numbers(run_dir) == numbers(straight)
    assert_same_state(straight / "checkpoint.pt", run_dir / "checkpoint.pt")
    for name in ("candidates/iteration_000002.pt", "candidates/iteration_000004.pt"):
        assert_same_state(straight / name, run_dir / name)


SWEEP_LAMBDAS = (0.0, 2.0)


def sweep_overrides(wm_run: Path, sweep_dir: Path) -> list[str]:
    cell = [o for o in policy_overrides(wm_run, sweep_dir / "unused") if not o.startswith(("lambda=", "run_dir="))]
    lambdas = ",".join(str(value) for value in SWEEP_LAMBDAS)
    return [*cell, f"lambdas=[{lambdas}]", "seeds=1", "final_eval_starts=3", f"sweep_dir={sweep_dir}"]


def sweep_rows(sweep_dir: Path) -> list[dict[str, str]]:
    """``sweep.csv`` without ``run_dir`` (the folder differs between two sweeps)."""
    with (sweep_dir / "sweep.csv").open() as file:
        return [{k: v for k, v in row.items() if k != "run_dir"} for row in csv.DictReader(file)]


def test_sweep_killed_in_its_second_cell_keeps_the_first_and_ends_as_an_uninterrupted_sweep(
    wm_run: Path, tmp_path: Path
) -> None:
    straight = tmp_path / "straight"
    run_sweep(*load_sweep_config(None, sweep_overrides(wm_run, straight)))

    sweep_dir, log = tmp_path / "sweep", tmp_path / "log.txt"
    first, second = (sweep_dir / "cells" / cell_name(value, 0) for value in SWEEP_LAMBDAS)
    process = start("sweep", sweep_overrides(wm_run, sweep_dir), log)
    kill_when(process, lambda: has_row(second), "row of the second cell", log)
    assert (first / "cell.json").exists() and not (second / "cell.json").exists()
    # Killed before the second cell's first checkpoint, it restarts from scratch: the uninterrupted numbers.
    assert not (second / "checkpoint.pt").exists(), "killed too late: the second cell wrote its first checkpoint"
    finished = {path: (path.stat().st_mtime_ns, path.read_bytes()) for path in first.rglob("*") if path.is_file()}

    assert main(["sweep", *sweep_overrides(wm_run, sweep_dir)]) == 0
    assert {path: (path.stat().st_mtime_ns, path.read_bytes()) for path in finished} == finished  # not retrained
    assert sorted(p for p in first.rglob("*") if p.is_file()) == sorted(finished)
    rows = sweep_rows(sweep_dir)
    assert [(float(row["penalty_lambda"]), int(row["seed"])) for row in rows] == [(value, 0) for value in SWEEP_LAMBDAS]
    assert rows == sweep_rows(straight)
    assert iteration_steps(second) == list(range(1, ITERATIONS + 1))
    assert numbers(second) == numbers(straight / "cells" / cell_name(SWEEP_LAMBDAS[1], 0))
