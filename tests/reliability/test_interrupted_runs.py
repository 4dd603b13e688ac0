"""A real ``mopo train-wm`` killed with SIGKILL and rerun: no duplicated rows, the same parameters as an
uninterrupted run, and one run per folder (a second one is refused naming the holder's PID)."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from mopo.cli.main import main
from tests.worldmodel.test_trainer import TINY, tiny_config
from worldmodel.base.lock import FolderLockedError
from worldmodel.base.metrics import read_jsonl
from worldmodel.training.trainer import Trainer

ROOT = Path(__file__).resolve().parents[2]
ITERATIONS = 8
# 8 minibatches per iteration make every iteration take long enough (~0.1 s and more) for a 5 ms poll to kill the
# run at a chosen row; one torch thread makes the subprocess and this process compute bit for bit alike.
RUN = [*TINY, f"truncation.iterations={ITERATIONS}", "optim.minibatches_per_iteration=8", "torch_threads=1"]


def overrides(data: Path, run_dir: Path, checkpoint_interval: int) -> list[str]:
    return [f"data.path={data}", f"run_dir={run_dir}", *RUN, f"log.checkpoint_interval={checkpoint_interval}"]


@pytest.fixture(scope="module")
def uninterrupted(linear_data: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, torch.Tensor]:
    trainer = Trainer(tiny_config(linear_data, tmp_path_factory.mktemp("straight"), *RUN[len(TINY) :]))
    trainer.fit()
    return {name: value.clone() for name, value in trainer.model.state_dict().items()}


def start_train_wm(args: list[str]) -> subprocess.Popen[bytes]:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    return subprocess.Popen(
        [sys.executable, "-m", "mopo.cli.main", "train-wm", *args], cwd=ROOT, env=env, stderr=subprocess.PIPE
    )


def wait_for_rows(run_dir: Path, rows: int, process: subprocess.Popen[bytes], timeout: float = 30.0) -> None:
    """Polls ``metrics.jsonl`` until it holds ``rows`` rows (the subprocess flushes every row)."""
    path = run_dir / "metrics.jsonl"
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists() and len(read_jsonl(path)) >= rows:
            return
        if process.poll() is not None:
            pytest.fail(f"train-wm ended early: {process.stderr.read().decode() if process.stderr else ''}")
        time.sleep(0.005)
    pytest.fail(f"no {rows} rows in {path} after {timeout} s")


def rerun_and_compare(linear_data: Path, run_dir: Path, interval: int, uninterrupted: dict[str, torch.Tensor]) -> None:
    assert main(["train-wm", *overrides(linear_data, run_dir, interval)]) == 0
    assert [row["step"] for row in read_jsonl(run_dir / "metrics.jsonl")] == list(range(1, ITERATIONS + 1))
    final = torch.load(run_dir / "checkpoint.pt", weights_only=True)
    assert final["iteration"] == ITERATIONS
    for name, value in uninterrupted.items():
        torch.testing.assert_close(final["model"][name], value, rtol=0, atol=0)  # same seed, same ops: bit equal


def test_killed_before_the_first_checkpoint(linear_data: Path, tmp_path: Path, uninterrupted) -> None:
    run_dir = tmp_path / "run"
    process = start_train_wm(overrides(linear_data, run_dir, checkpoint_interval=6))
    try:
        wait_for_rows(run_dir, 1, process)
        # a second run on the folder is refused while the first holds it, naming the holder
        with pytest.raises(FolderLockedError, match=rf"{run_dir} is in use by train-wm \(process {process.pid}\)"):
            Trainer(tiny_config(linear_data, run_dir, *RUN[len(TINY) :])).fit()
        process.kill()  # SIGKILL: no handler runs, the lock dies with the process
        process.wait(timeout=10)
    finally:
        process.kill()
    assert not (run_dir / "checkpoint.pt").exists() and len(read_jsonl(run_dir / "metrics.jsonl")) >= 1
    rerun_and_compare(linear_data, run_dir, 6, uninterrupted)


def test_killed_after_a_checkpoint(linear_data: Path, tmp_path: Path, uninterrupted) -> None:
    run_dir = tmp_path / "run"
    process = start_train_wm(overrides(linear_data, run_dir, checkpoint_interval=3))
    try:
        wait_for_rows(run_dir, 4, process)  # iteration 3's checkpoint is written before row 4
        process.kill()
        process.wait(timeout=10)
    finally:
        process.kill()
    assert torch.load(run_dir / "checkpoint.pt", weights_only=True)["iteration"] in (3, 6)
    rerun_and_compare(linear_data, run_dir, 3, uninterrupted)
