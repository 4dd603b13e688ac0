"""The ``processes`` backend of the cell engine (:mod:`mopo.experiments.cells`): every cell in a fresh process of this
machine, ``workers`` at a time, with the standard library only.

Each attempt of a cell is a new ``spawn`` process (nothing inherited from the command's process but its working
directory and ``sys.path``; a cell never sees another cell's state) that sets the cell's torch threads and calls the
cell function exactly as the local backend does; its progress updates, then its record or its error, come back
through a pipe in the order it sent them. So the numbers equal the local backend's, and the folders are the ones
every backend writes and reads back.

No cell outlives the command: a cell's process ignores Ctrl-C (SIGINT), which the command answers by ending every
cell's process before it stops; and a cell's process ends itself the moment the command's process is gone (killed,
even with SIGKILL), so that a rerun finds no stale writer and resumes every unfinished cell from its checkpoint.
"""

from __future__ import annotations

import multiprocessing
import os
import pickle
import signal
import threading
import traceback
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from multiprocessing.process import BaseProcess
from typing import Any

from mopo.experiments.cells import (
    CellFunction,
    CellJob,
    CellsConfig,
    ProgressCallback,
    Schedule,
    cell_threads,
    one_line,
    remote_cell,
    usable_cpus,
)

EXIT_GRACE_S = 10.0
"""Seconds a cell's process may take to exit after its last message (or after SIGTERM) before it is killed."""


class CellProcessError(RuntimeError):
    """A cell's process that ended without a result, or an error of a cell that could not travel back as itself."""


class RemoteTraceback(Exception):
    """The traceback of an error raised in a cell's process, as text; the ``__cause__`` of the error the command
    gets, so that ``--debug`` shows where in the cell it was raised."""

    def __init__(self, text: str) -> None:
        super().__init__(text)
        self.text = text

    def __str__(self) -> str:
        return f"\n{self.text}"


def workers(config: CellsConfig) -> int:
    """Cells at a time: ``config.workers``, or as many as the usable cores hold cells of ``cell_cpus``."""
    return config.workers or max(1, int(usable_cpus() / config.cell_cpus))


@dataclass
class _Running:
    """A cell's process and what its messages are reported as."""

    job: CellJob
    attempt: int
    process: BaseProcess
    progress: ProgressCallback | None


def run_in_processes(schedule: Schedule, config: CellsConfig) -> None:
    """Runs the schedule's cells, each in a process of its own, :func:`workers` at a time, in the order the
    schedule gives them; the outcomes land in ``schedule``. Every cell's process has ended when this returns or
    raises (KeyboardInterrupt included)."""
    context = multiprocessing.get_context("spawn")
    threads, cwd, slots = cell_threads(config), os.getcwd(), workers(config)
    running: dict[Connection, _Running] = {}
    ended: list[BaseProcess] = []

    def start(job: CellJob, attempt: int) -> None:
        receiver, sender = context.Pipe(duplex=False)
        process = context.Process(
            target=_cell_process, args=(job.fn, job.args, threads, cwd, sender), name=f"mopo cell {job.name}"
        )
        schedule.reporter.status(job, "running")
        process.start()
        sender.close()  # the child holds the only writer now: its end closes the pipe (EOF) however it ends
        running[receiver] = _Running(job, attempt, process, schedule.reporter.tagged(job))

    try:
        while True:
            while len(running) < slots and (job := schedule.next_ready()) is not None:
                start(job, 1)
            if not running:
                return
            for receiver in wait(list(running)):
                cell = running[receiver]
                kind, *payload = _receive(receiver, cell.process)
                if kind == "progress":
                    if cell.progress is not None:
                        cell.progress(payload[0])
                    continue
                del running[receiver]
                receiver.close()
                ended.append(cell.process)
                if kind == "done":
                    schedule.finished(cell.job, payload[0])
                elif schedule.failed(cell.job, cell.attempt, payload[0]):
                    start(cell.job, cell.attempt + 1)
            ended = [process for process in ended if process.exitcode is None]  # reaps the ones that exited
    finally:
        for cell in running.values():
            cell.process.terminate()
        for process in [*ended, *(cell.process for cell in running.values())]:
            process.join(EXIT_GRACE_S)
            if process.is_alive():
                process.kill()
                process.join()


def _receive(receiver: Connection, process: BaseProcess) -> tuple[Any, ...]:
    """The next message of a cell's process: ``("progress", update)``, ``("done", record)`` or ``("error", error)``
    (a process that ended without a result is an error too)."""
    try:
        kind, *payload = receiver.recv()
    except EOFError:
        process.join(EXIT_GRACE_S)
        return "error", CellProcessError(f"the cell's process ended (exit code {process.exitcode}) without a result")
    if kind == "error":
        error, text = payload
        error.__cause__ = RemoteTraceback(text)
        return "error", error
    return kind, *payload


def _cell_process(fn: CellFunction, args: tuple[Any, ...], threads: int, cwd: str, sender: Connection) -> None:
    """The body of a cell's process: the cell as :func:`mopo.experiments.cells.remote_cell` runs it, its progress, then
    its record or error, sent to the command's process."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the command's to answer: it ends this process
    _exit_with_parent()
    try:
        record = remote_cell(fn, args, threads, cwd, lambda update: sender.send(("progress", update)))
    except Exception as error:
        sender.send(("error", _travelling(error), traceback.format_exc()))
    else:
        sender.send(("done", record))
    finally:
        sender.close()


def _exit_with_parent() -> None:
    """Ends this process as soon as the process that started it is gone (its sentinel pipe closes when it dies)."""
    parent = multiprocessing.parent_process()
    if parent is None:
        return

    def watch() -> None:
        wait([parent.sentinel])
        os._exit(1)

    threading.Thread(target=watch, name="exit with the command", daemon=True).start()


def _travelling(error: Exception) -> Exception:
    """``error`` itself if it survives the pipe's pickling, else a :class:`CellProcessError` with its text (an
    exception whose constructor takes other arguments than its ``args`` cannot be rebuilt from them)."""
    try:
        pickle.loads(pickle.dumps(error))
    except Exception:
        return CellProcessError(one_line(error))
    return error
