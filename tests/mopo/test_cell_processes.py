"""The processes backend of the cell engine: as many cells at a time as the cores hold, each with its torch threads;
a cell's process that dies is retried, an error that cannot travel arrives by its text, every error with the
cell's traceback; and neither Ctrl-C nor a killed command leaves a cell's process behind, while a rerun resumes.
(That its numbers equal the local backend's is in test_cells.py, beside the other backends.)"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

import mopo.experiments.cell_processes
from mopo.experiments.cell_processes import CellProcessError, RemoteTraceback, workers
from mopo.experiments.cells import CellJob, CellsConfig, CellsFailedError, run_cells
from tests.mopo.cell_functions import sleepy_cell, threads_cell, troubled_cell

ROOT = Path(__file__).resolve().parents[2]


def test_workers_fill_the_usable_cores_and_each_cell_gets_its_threads(monkeypatch, tmp_path: Path) -> None:
    monkeypatch.setattr(mopo.experiments.cell_processes, "usable_cpus", lambda: 2)
    assert [workers(CellsConfig(cell_cpus=cpus)) for cpus in (1.0, 2.0, 4.0, 0.6)] == [2, 1, 1, 3]
    assert workers(CellsConfig(workers=5, cell_cpus=2.0)) == 5
    monkeypatch.chdir(tmp_path)
    (record,) = run_cells([CellJob("threads", {}, threads_cell, ())], CellsConfig(backend="processes", cell_cpus=2))
    assert record == {"threads": 2, "cwd": str(tmp_path)}


def test_a_dead_cell_process_is_retried_and_errors_come_back_with_the_cells_traceback(tmp_path: Path) -> None:
    troubles = ("exits", "odd", "plain")
    jobs = [CellJob(t, {"variant": t}, troubled_cell, (str(tmp_path / t), t)) for t in troubles]
    updates: list[dict] = []
    with pytest.raises(CellsFailedError) as error:
        run_cells(jobs, CellsConfig(backend="processes", workers=2), updates.append)
    retries = {u["variant"]: u["status"] for u in updates if u["status"].startswith("retrying after")}
    ended = "the cell's process ended (exit code 3) without a result"
    assert retries["exits"] == f"retrying after CellProcessError: {ended}"
    assert {u["variant"]: u["status"] for u in updates}["exits"] == "done"
    odd, plain = error.value.failures["odd"], error.value.failures["plain"]
    assert isinstance(odd, CellProcessError) and str(odd) == "TwoPartError: the lock is held"
    assert type(plain) is ValueError and str(plain) == "a plain error"
    for failure, line in ((odd, 'raise TwoPartError("the lock is held", 7)'), (plain, 'raise ValueError("a plain')):
        assert isinstance(failure.__cause__, RemoteTraceback) and line in str(failure.__cause__)
        assert "in troubled_cell" in failure.__cause__.text


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie left for its new parent to reap has ended)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (FileNotFoundError, ProcessLookupError):
        return False


def _until(condition: Callable[[], bool], seconds: float, what: str) -> None:
    deadline = time.monotonic() + seconds
    while not condition():
        assert time.monotonic() < deadline, f"{what} within {seconds} s"
        time.sleep(0.1)


COMMAND = """
import sys
from mopo.experiments.cells import CellJob, CellsConfig, run_cells
from tests.mopo.cell_functions import sleepy_cell
folder = sys.argv[1]
jobs = [CellJob(n, {}, sleepy_cell, (f"{folder}/{n}", s)) for n, s in (("quick", 0.0), ("slow", 600.0))]
run_cells(jobs, CellsConfig(backend="processes", workers=2))
"""


@pytest.mark.skipif(not Path("/proc/self/stat").is_file(), reason="reads process states from /proc (Linux)")
@pytest.mark.parametrize("how", ["ctrl-c", "kill -9"])
def test_stopping_the_command_ends_its_cells_and_a_rerun_resumes(how: str, tmp_path: Path) -> None:
    """Ctrl-C reaches the whole process group, as a terminal sends it; ``kill -9`` the command's process alone."""
    command = [sys.executable, "-c", COMMAND, str(tmp_path)]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    # A command started from a terminal takes Ctrl-C; one started under nohup or in a background job inherits
    # SIGINT ignored (and so would its cells), so the command gets the terminal's disposition back first.
    parent = subprocess.Popen(
        command,
        cwd=ROOT,
        env=env,
        start_new_session=True,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        slow_runs = tmp_path / "slow" / "runs"
        _until(lambda: (tmp_path / "quick" / "cell.json").is_file() and slow_runs.is_file(), 120, "both cells started")
        pid = int(slow_runs.read_text().split()[0])
        if how == "ctrl-c":
            os.killpg(parent.pid, signal.SIGINT)
        else:
            parent.kill()
        _, stderr = parent.communicate(timeout=60)
        assert how == "kill -9" or "KeyboardInterrupt" in stderr
        _until(lambda: not _alive(pid), 30, "the slow cell's process ended")
    finally:
        if parent.poll() is None:
            os.killpg(parent.pid, signal.SIGKILL)
            parent.wait()
    assert not (tmp_path / "slow" / "cell.json").exists()

    # The rerun reads the finished cell back and runs the unfinished one again, from the start it resumes from.
    jobs = [CellJob(n, {}, sleepy_cell, (str(tmp_path / n), 0.0)) for n in ("quick", "slow")]
    records = run_cells(jobs, CellsConfig(backend="processes", workers=2))
    assert records == [{"slept": 0.0}, {"slept": 0.0}]
    assert [len((tmp_path / n / "runs").read_text().split()) for n in ("quick", "slow")] == [1, 2]
