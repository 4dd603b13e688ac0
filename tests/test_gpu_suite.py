"""The GPU benchmark suite (``benchmarks/gpu_suite.py``) at its tiny sizes on the CPU, so that the one command a GPU
machine runs cannot rot: every step runs, every cell of its table holds a number for TF32 off and on, and the JSON
holds the table and each step's command, time and rows, both precisions from one run of each script."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_the_gpu_suite_runs_every_step_at_tiny_sizes(tmp_path: Path) -> None:
    command = [sys.executable, "benchmarks/gpu_suite.py", "--tiny", "--device", "cpu", "--threads", "1"]
    env = {**os.environ, "MPLBACKEND": "Agg", "OMP_NUM_THREADS": "1"}
    done = subprocess.run([*command, "--out", str(tmp_path)], cwd=ROOT, env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stdout + done.stderr
    record = json.loads((tmp_path / "gpu_suite.json").read_text())
    assert record["failed"] == []
    benchmarks = [row["benchmark"] for row in record["table"]]
    assert benchmarks == [
        "world model, paper scale, fixed-32",
        "imagination (per-head, calm)",
        "training (ensemble)",
        "training (per_head)",
        "MOPO-PPO iteration (ANYmal-D)",
        "rsl-rl PPO iteration (batched MuJoCo ANYmal-D)",
    ]
    for row in record["table"]:  # a number (with its % of peak or GFLOP/s) for both precisions, and their ratio
        off, on = (float(row[precision].split(" (")[0].replace(",", "")) for precision in ("TF32 off", "TF32 on"))
        assert off >= 0 and on >= 0, row
        assert float(row["on / off"]) == pytest.approx(on / off, rel=0.01) if off > 0 else row["on / off"] == "", row
    steps = record["steps"]
    assert set(steps) == {"collect", "world_model", "imagination", "training", "ppo_iteration"}
    for name in ("world_model", "imagination", "training", "ppo_iteration"):  # both precisions timed in one run
        assert {row["precision"] for row in steps[name]["rows"]} == {"fp32", "tf32"}, name
    split = record["ppo_split"]  # the iteration's split, both loops and precisions, as ppo_iteration.py printed it
    assert {(row["precision"], row["env"]) for row in split} == {
        (precision, env) for precision in ("fp32", "tf32") for env in ("imagination", "simulator")
    }
    table = (tmp_path / "gpu_suite.md").read_text()
    assert "| benchmark | size | unit | TF32 off | TF32 on | on / off |" in table and table in done.stdout
    assert "| precision | env | N | steps/env | env step [s (%)] |" in table
