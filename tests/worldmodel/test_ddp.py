"""Data-parallel world-model training: 2 gloo processes on the CPU train the model one process trains.

One real 2-process run (torch.multiprocessing spawn, the torchrun environment variables set by hand, a free port)
covers the bootstrap warm-up, a full-horizon warm-up and adaptive-truncated main iterations; it is compared with
a single process on the same global minibatch, and its checkpoint is resumed by a single process.
"""

from __future__ import annotations

import os
import shutil
import socket
import time
from pathlib import Path
from typing import Any

import pytest
import torch

from tests.worldmodel.test_trainer import tiny_config, write_linear_dataset
from worldmodel.base.metrics import read_jsonl
from worldmodel.training.trainer import Trainer

# 2 bootstrap single-step iterations, 1 full-horizon one, then adaptive main iterations whose batch-mean u
# (about 0.016 at step 1, 0.028 at step 32 on this data) crosses T = 0.021 mid-rollout: they stop near step 20.
ADAPTIVE = [
    "truncation.mode=adaptive",
    "truncation.threshold=0.021",
    "truncation.warmup_single_iterations=2",
    "truncation.warmup_full_iterations=1",
]
ITERATIONS = 5
PROCESSES = 2
TIMEOUT_S = 180.0
# float32 sums in another order (each shard's loss and uncertainty, then the all-reduce) differ by a few ulp
# (~1e-7 relative) per minibatch; Adam and 10 minibatches of updates keep that well under 1e-5.
RTOL, ATOL = 1e-5, 1e-6
LOGGED = ("world_model/loss_", "world_model/train_epistemic/", "world_model/val_")


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _train_rank(rank: int, port: int, dataset: Path, run_dir: Path, out: Path) -> None:
    """One torchrun-like process: trains and saves what the test compares to ``out/rank{rank}.pt``."""
    os.environ.update(
        RANK=str(rank), LOCAL_RANK=str(rank), WORLD_SIZE=str(PROCESSES), MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port)
    )
    torch.set_num_threads(1)
    updates: list[dict[str, Any]] = []
    trainer = Trainer(
        tiny_config(dataset, run_dir, *ADAPTIVE, f"truncation.iterations={ITERATIONS}"), progress=updates.append
    )
    trainer.fit()
    result = {"lengths": trainer.rollout_lengths, "model": trainer.model.state_dict(), "progress": len(updates)}
    torch.save(result, out / f"rank{rank}.pt")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_linear_dataset(tmp_path_factory.mktemp("data") / "linear")


@pytest.fixture(scope="module")
def two_processes(dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[dict[str, Any]]]:
    """The run folder of a 2-process run and what each rank saved."""
    out = tmp_path_factory.mktemp("ddp")
    context = torch.multiprocessing.get_context("spawn")
    port = _free_port()
    processes = [
        context.Process(target=_train_rank, args=(rank, port, dataset, out / "run", out)) for rank in range(PROCESSES)
    ]
    for process in processes:
        process.start()
    deadline = time.monotonic() + TIMEOUT_S
    for process in processes:
        process.join(max(0.0, deadline - time.monotonic()))
    hung = [process for process in processes if process.is_alive()]
    for process in hung:
        process.kill()
        process.join()
    assert not hung, f"the 2-process run did not finish within {TIMEOUT_S:.0f} s"
    assert [process.exitcode for process in processes] == [0] * PROCESSES
    return out / "run", [torch.load(out / f"rank{rank}.pt", weights_only=True) for rank in range(PROCESSES)]


@pytest.fixture(scope="module")
def one_process(dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[list, list, list[float]]:
    """One process, same global minibatch, one iteration longer: metrics and parameters after every iteration,
    and the rollout lengths."""
    config = tiny_config(
        dataset, tmp_path_factory.mktemp("single") / "run", *ADAPTIVE, f"truncation.iterations={ITERATIONS + 1}"
    )
    trainer = Trainer(config)
    metrics, params = [], []
    for _ in range(ITERATIONS + 1):
        metrics.append(trainer.train_iteration())
        params.append({name: value.clone() for name, value in trainer.model.state_dict().items()})
    assert trainer.rollout_lengths[:3] == [1, 1, 32]
    assert all(4 < length < 32 for length in trainer.rollout_lengths[3:]), trainer.rollout_lengths
    return metrics, params, trainer.rollout_lengths


def _assert_same_metrics(row: dict[str, float], expected: dict[str, float]) -> None:
    keys = [key for key in expected if key.startswith(LOGGED)]
    assert len(keys) > 32 and all(key in row for key in keys)
    torch.testing.assert_close([row[key] for key in keys], [expected[key] for key in keys], rtol=RTOL, atol=ATOL)


def test_two_processes_train_the_model_one_process_trains(two_processes, one_process) -> None:
    run_dir, ranks = two_processes
    metrics, params, lengths = one_process
    # The all-reduced batch-mean u makes both ranks stop every rollout at the step one process stops at.
    assert ranks[0]["lengths"] == ranks[1]["lengths"] == lengths[:ITERATIONS]
    # Both ranks apply the same summed gradients: their models stay bitwise identical.
    for name, value in ranks[0]["model"].items():
        torch.testing.assert_close(ranks[1]["model"][name], value, rtol=0, atol=0)
        torch.testing.assert_close(value, params[ITERATIONS - 1][name], rtol=RTOL, atol=ATOL)
    # Rank 0 alone logs and reports progress: one metrics row per iteration, not one per process.
    rows = read_jsonl(run_dir / "metrics.jsonl")
    assert [row["step"] for row in rows] == list(range(1, ITERATIONS + 1))
    for row, expected in zip(rows, metrics[:ITERATIONS], strict=True):
        _assert_same_metrics(row, expected)
    assert [rank["progress"] for rank in ranks] == [ITERATIONS, 0]
    assert (run_dir / "calibration.json").exists()


def test_one_process_resumes_a_two_process_checkpoint(
    dataset: Path, two_processes, one_process, tmp_path: Path
) -> None:
    run_dir, ranks = two_processes
    metrics, params, lengths = one_process
    resumed_dir = tmp_path / "run"
    shutil.copytree(run_dir, resumed_dir)
    trainer = Trainer(tiny_config(dataset, resumed_dir, *ADAPTIVE, f"truncation.iterations={ITERATIONS + 1}"))
    assert trainer.resume_if_possible() and trainer.iteration == ITERATIONS
    for name, value in trainer.model.state_dict().items():
        torch.testing.assert_close(value, ranks[0]["model"][name], rtol=0, atol=0)
    last = trainer.fit()
    assert trainer.rollout_lengths == lengths
    _assert_same_metrics(last, metrics[ITERATIONS])
    for name, value in trainer.model.state_dict().items():
        torch.testing.assert_close(value, params[ITERATIONS][name], rtol=RTOL, atol=ATOL)
    assert [row["step"] for row in read_jsonl(resumed_dir / "metrics.jsonl")] == list(range(1, ITERATIONS + 2))
