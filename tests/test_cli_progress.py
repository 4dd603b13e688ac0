"""Progress of a command run through a pipe (a log, CI): plain lines, one per update that is shown, no bar, and
at most one per interval unless the stage, cell or phase changes."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from mopo.cli.progress import Progress
from tests.worldmodel.test_trainer import TINY, write_linear_dataset

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_linear_dataset(tmp_path_factory.mktemp("progress") / "linear", segments=16)


def _train_wm(dataset: Path, run_dir: Path, seconds: str) -> list[str]:
    """stderr lines of ``mopo train-wm`` (8 iterations: 3 single-step, 2 full-horizon warm-up, 3 main)."""
    command = [sys.executable, "-m", "mopo.cli.main", "train-wm", f"data.path={dataset}", f"run_dir={run_dir}", *TINY]
    env = {**os.environ, "MOPO_PROGRESS_SECONDS": seconds, "OMP_NUM_THREADS": "1"}
    done = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return done.stderr.splitlines()


def test_every_update_is_its_own_plain_line(dataset: Path, tmp_path: Path) -> None:
    lines = _train_wm(dataset, tmp_path / "run", "0")
    assert len(lines) == 8  # an interval of 0 s shows every iteration
    for iteration, line in enumerate(lines, start=1):
        assert line.startswith("train-wm ") and f": iteration {iteration}/8, rollout length " in line
        assert ": ," not in line and "\r" not in line and line.endswith(" elapsed")
    assert lines[0].startswith("train-wm warmup_single: ") and lines[-1].startswith("train-wm main: ")


def test_between_intervals_only_stage_cell_and_phase_changes_and_the_last_update_are_shown(monkeypatch, capsys) -> None:
    monkeypatch.setenv("MOPO_PROGRESS_SECONDS", "1000")
    with Progress("pipeline") as progress:  # stderr is pytest's capture here, not a terminal
        for iteration in range(1, 4):
            info = {"iteration": iteration, "iterations": 66, "mean_return": 3.25, "transitions_per_second": 1700.4}
            progress.update(info, "collect")
        progress.update({"iteration": 1, "total": 9, "phase": "warmup_single", "world_model/val_rmse_mean": 0.5}, "wm")
        progress.update({"iteration": 2, "total": 9, "phase": "main", "world_model/val_rmse_mean": float("nan")}, "wm")
        progress.update({"cell": 0, "cells": 2, "lambda": 1.0, "seed": 0}, "sweep")
        progress.update({"iteration": 1, "total": 3, "sim/return": -2.0}, "sweep")
        progress.update({"iteration": 2, "total": 3, "sim/return": -1.0}, "sweep")
    lines = [re.sub(r",? ?\d\d:\d\d elapsed$", "", line) for line in capsys.readouterr().err.splitlines()]
    assert lines == [
        "pipeline collect: iteration 1/66, return 3.2, 1,700 tr/s",
        "pipeline wm warmup_single: iteration 1/9, val RMSE 0.500",
        "pipeline wm main: iteration 2/9",  # a NaN is left out
        "pipeline sweep cell 1/2 (λ 1, seed 0):",
        "pipeline sweep cell 1/2 (λ 1, seed 0): iteration 2/3, sim return -1.0",  # the last update, at the end
    ]
