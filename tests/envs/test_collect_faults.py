"""Collect under faults: crash states of the swap built on disk, a real `mopo collect` SIGKILLed, two at once."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from worldmodel import staging
from worldmodel.lock import FolderLock, FolderLockedError

OUTPUTS = ("dataset", "behaviour.jsonl", "ppo_final.pt", "ppo")
ROOT = Path(__file__).resolve().parents[2]
TINY = ["task=ant27", "num_envs=2", "num_steps_per_env=16", "max_segment_length=30", "tensorboard=false"]


def put(folder: Path, version: str, names: tuple[str, ...] = OUTPUTS) -> None:
    """Outputs whose content says which collection wrote them."""
    for name in names:
        if name in ("dataset", "ppo"):
            (folder / name).mkdir(parents=True)
            (folder / name / "content").write_text(version)
        else:
            folder.mkdir(parents=True, exist_ok=True)
            (folder / name).write_text(version)


def versions(folder: Path) -> dict[str, str]:
    found = {}
    for name in OUTPUTS:
        file = folder / name / "content" if name in ("dataset", "ppo") else folder / name
        if file.exists():
            found[name] = file.read_text()
    return found


def test_swap_states_recover_to_one_complete_copy(tmp_path: Path) -> None:
    out = tmp_path / "out"
    put(out, "old")  # old_only, with the leftover of a finished swap's cleanup
    put(out / staging.REPLACED, "older", ("dataset",))
    assert staging.recover(out, OUTPUTS) == "old_only" and versions(out) == dict.fromkeys(OUTPUTS, "old")
    assert not (out / staging.REPLACED).exists()

    put(out / staging.STAGING, "new", ("dataset", "behaviour.jsonl"))  # killed while collecting
    assert staging.recover(out, OUTPUTS) == "incomplete_staging" and versions(out) == dict.fromkeys(OUTPUTS, "old")

    put(out / staging.STAGING, "new", ("dataset", "behaviour.jsonl", "ppo_final.pt"))  # complete, no tensorboard
    (out / staging.STAGING / staging.MARKER).write_text(
        json.dumps({"items": ["behaviour.jsonl", "dataset", "ppo_final.pt"]})
    )
    assert staging.recover(out, OUTPUTS) == "staged_complete"
    assert versions(out) == {"dataset": "new", "behaviour.jsonl": "new", "ppo_final.pt": "new"}  # old ppo/ went too
    assert sorted(p.name for p in out.iterdir()) == ["behaviour.jsonl", "dataset", "ppo_final.pt"]


@pytest.mark.parametrize("moved", [["dataset"], ["dataset", "behaviour.jsonl"], list(OUTPUTS)])
def test_half_swapped_rolls_forward(tmp_path: Path, moved: list[str]) -> None:
    """Killed after some renames: the moved old names sit in .replaced, the moved new ones in out."""
    out = tmp_path / "out"
    put(out, "old")
    put(out / staging.STAGING, "new")
    (out / staging.STAGING / staging.MARKER).write_text(json.dumps({"items": list(OUTPUTS)}))
    (out / staging.REPLACED).mkdir()
    for name in moved:
        os.replace(out / name, out / staging.REPLACED / name)
        os.replace(out / staging.STAGING / name, out / name)
    assert staging.recover(out, OUTPUTS) == "half_swapped"
    assert versions(out) == dict.fromkeys(OUTPUTS, "new")
    assert not (out / staging.STAGING).exists() and not (out / staging.REPLACED).exists()


_HOLD = (
    "import sys, time; from worldmodel.lock import FolderLock\nwith FolderLock(sys.argv[1], 'test'):\n"
    "    print('held', flush=True); time.sleep(60)"
)


def test_lock_refuses_a_second_holder_naming_its_pid_and_takes_over_a_dead_one(tmp_path: Path) -> None:
    child = subprocess.Popen([sys.executable, "-c", _HOLD, str(tmp_path)], stdout=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        assert child.stdout.readline().strip() == "held"
        with pytest.raises(FolderLockedError, match=rf"in use by test \(process {child.pid}\)") as error:
            FolderLock(tmp_path).acquire()
        assert error.value.pid == child.pid and "\n" not in str(error.value)
    finally:
        os.kill(child.pid, signal.SIGKILL)
        child.wait(timeout=10)
    with FolderLock(tmp_path, "again") as lock:  # the dead holder's PID is still in the file
        assert lock.stale_pid == child.pid
    assert not (tmp_path / ".lock").exists()


def run_collect(out: Path, *overrides: str) -> subprocess.Popen:
    command = [sys.executable, "-m", "mopo.cli", "collect", *TINY, f"out_dir={out}", *overrides]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.Popen(command, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


RUN_TIMEOUT = 300.0
"""Seconds a tiny collect subprocess may take (importing torch and MuJoCo included): a bound on a hung run, not a
speed check, so it is generous; under a loaded CI machine the imports alone have taken over 20 s."""


def wait_for(condition, timeout: float = RUN_TIMEOUT) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.05)


def rows(file: Path) -> list[int]:
    return [json.loads(line)["step"] for line in file.read_text().splitlines()]


@pytest.mark.slow
def test_sigkilled_overwrite_keeps_the_old_collection_and_the_rerun_has_no_duplicates(tmp_path: Path) -> None:
    out = tmp_path / "out"
    first = run_collect(out, "iterations=2")
    assert first.wait(timeout=RUN_TIMEOUT) == 0, first.stderr.read()
    old = (out / "dataset" / "states.f32").read_bytes(), (out / "behaviour.jsonl").read_text()
    killed = run_collect(out, "iterations=200", "overwrite=true", "seed=1")
    staged = out / staging.STAGING / "behaviour.jsonl"
    try:
        wait_for(lambda: staged.exists() and len(staged.read_text().splitlines()) >= 2)
    finally:
        os.kill(killed.pid, signal.SIGKILL)
        killed.wait(timeout=10)
    assert ((out / "dataset" / "states.f32").read_bytes(), (out / "behaviour.jsonl").read_text()) == old
    rerun = run_collect(out, "iterations=3", "overwrite=true", "seed=1")
    assert rerun.wait(timeout=RUN_TIMEOUT) == 0, rerun.stderr.read()
    summary = json.loads(rerun.stdout.read())
    assert summary["recovered"] == "incomplete_staging" and summary["stale_lock_pid"] == killed.pid
    assert rows(out / "behaviour.jsonl") == [0, 1, 2] and summary["dataset_summary"]["transitions"] == 3 * 2 * 16
    assert sorted(p.name for p in out.iterdir()) == sorted(OUTPUTS[:3])


@pytest.mark.slow
def test_a_second_collect_into_the_same_folder_is_refused_with_the_pid(tmp_path: Path) -> None:
    out = tmp_path / "out"
    first = run_collect(out, "iterations=200")
    try:
        wait_for(lambda: (out / staging.STAGING / "behaviour.jsonl").exists())
        second = run_collect(out, "iterations=1", "overwrite=true")
        assert second.wait(timeout=RUN_TIMEOUT) == 2
        error = second.stderr.read().strip().splitlines()
        assert len(error) == 1 and f"process {first.pid}" in error[0] and "collect" in error[0], error
        assert (out / staging.STAGING / "dataset").is_dir(), "the refused run deleted nothing"
    finally:
        os.kill(first.pid, signal.SIGKILL)
        first.wait(timeout=10)
