"""The engine of grids of cells (``mopo sweep``, ``mopo compare``, ``mopo pipeline``): one after another here, each
in a process of its own on this machine, or as Ray tasks.

A cell is one call of a module-level cell function (:func:`mopo.experiments.sweep.run_cell`,
:func:`mopo.experiments.compare.run_cell`) that writes its own run folder and ``cell.json`` and returns its record; a
finished cell is read back from its ``cell.json`` by the same function. The ``local`` backend calls it in this process;
the ``processes`` backend (:mod:`mopo.experiments.cell_processes`, standard library only) runs the very same call in a
fresh process of this machine, ``workers`` at a time; the ``ray`` backend runs it as a Ray task
(``ray.remote(num_cpus=cell_cpus, num_gpus=cell_gpus)``) on this machine or on a cluster. The folders are the same
either way, so a grid interrupted under one backend resumes under another. A cell may need others to finish first
(:attr:`CellJob.after`: the pipeline's sweep needs its world model); every backend starts it only then. Every backend
retries a cell that raised once, goes on with the others, reports each cell as it starts, finishes or fails, and ends
with :class:`CellsFailedError` naming the cells that failed twice (and those not run because a cell they need failed).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import torch

from worldmodel.base.errors import ConfigError, name_some
from worldmodel.base.ranges import bounded, check_ranges

Backend = Literal["local", "processes", "ray"]
ProgressCallback = Callable[[dict[str, Any]], None]
CellFunction = Callable[..., dict[str, Any]]
"""``job.fn(*job.args, progress=callback) -> record``; module-level, so that a process or Ray pickles it by
reference."""

ATTEMPTS = 2
"""Runs of a cell that raises before it counts as failed: the first and one retry."""


@dataclass
class CellsConfig:
    """Where the cells of a grid run: the keys ``backend``, ``workers``, ``ray_address``, ``cell_cpus``,
    ``cell_gpus`` of the configs that subclass it (:class:`~mopo.experiments.sweep.SweepConfig`,
    :class:`~mopo.experiments.compare.CompareConfig`, :class:`~mopo.experiments.pipeline.PipelineConfig`)."""

    backend: Backend = "local"
    """``local``: the cells one after another in this process; ``processes``: each cell in a fresh process of this
    machine, ``workers`` at a time (nothing to install); ``ray``: every cell a Ray task, as many at a time as the Ray
    instance's CPUs and GPUs allow. All three write the same folders and the same numbers."""
    workers: int = bounded(0, low=0)
    """Cells at a time of the processes backend; 0: as many as this machine's usable cores hold cells of
    ``cell_cpus`` each (``floor(cores / cell_cpus)``, at least 1; the cores of ``taskset`` where it is used)."""
    ray_address: str | None = None
    """Ray cluster to connect to (``auto``: the one this node belongs to, or ``ray://<head>:10001``); None starts a
    Ray instance on this machine's cores for the command. The run folders must be on a filesystem every node
    shares, at the same path (relative paths are taken from this command's working directory)."""
    cell_cpus: float = bounded(1.0, low=0, open_low=True)
    """CPUs of each cell: its torch threads are this, rounded down, at least 1 (processes and ray backends; a cell
    whose own config sets ``torch_threads`` uses that while it trains), and what Ray reserves for it."""
    cell_gpus: float = bounded(0.0, low=0)
    """GPUs Ray reserves for each cell (0.5: two cells share one GPU); with 0 set ``device=cpu`` (ray backend only;
    a process of the processes backend uses the device its cell's config names)."""

    def __post_init__(self) -> None:
        check_ranges(self)


@dataclass(frozen=True)
class CellJob:
    """One cell of a grid.

    Attributes:
        name: Unique name of the cell (its folder), used in failure messages.
        info: Its progress tags (``{"lambda": 0.5, "seed": 1}``, ``{"variant": "adaptive", "seed": 0}``).
        fn: The cell function (:data:`CellFunction`); the cells of one grid may have different ones.
        args: Positional arguments of the cell function (picklable for the processes and ray backends).
        after: Names of cells, earlier in the same grid, that must finish before this one starts; if one of them
            fails, this one fails without running.
    """

    name: str
    info: dict[str, Any]
    fn: CellFunction
    args: tuple[Any, ...]
    after: tuple[str, ...] = ()


class CellsFailedError(RuntimeError):
    """Cells that raised on both attempts (or were not run because a cell they need failed); every other cell
    finished and wrote its ``cell.json``.

    Attributes:
        failures: The error of each failed cell, by cell name.
    """

    def __init__(self, failures: dict[str, BaseException]) -> None:
        self.failures = failures
        name, first = next(iter(failures.items()))  # a cell that ran: the ones not run come after what they need
        skipped = sum(isinstance(error, PrerequisiteFailedError) for error in failures.values())
        also = f" and {skipped} were not run, needing a failed one" if skipped else ""
        super().__init__(
            f"{len(failures) - skipped} cell(s) failed twice (run and retry){also}: {name_some(list(failures))} "
            f"({name}: {one_line(first)}); the other cells finished; fix the cause and rerun the same command to run "
            "only the unfinished cells"
        )


class PrerequisiteFailedError(RuntimeError):
    """A cell that was not run because a cell it needs (:attr:`CellJob.after`) failed."""


def one_line(error: BaseException) -> str:
    """``TypeName: first line of the message``, as every failure is reported."""
    return f"{type(error).__name__}: {error}".splitlines()[0]


def run_cells(
    jobs: Sequence[CellJob], config: CellsConfig, progress: ProgressCallback | None = None
) -> list[dict[str, Any]]:
    """Runs every job's cell function on ``config.backend``; returns the records in the order of ``jobs``.

    Cells start in the order of ``jobs``, a cell with :attr:`CellJob.after` once those cells finished. Progress
    updates are the job's ``info`` with ``cell``, ``cells`` and a ``status`` (``running``, ``queued``, ``done``,
    ``retrying after ...``, ``failed: ...``); the local and processes backends also pass the cell's own updates on,
    tagged the same way.

    Raises:
        CellsFailedError: After all the other cells finished, if some cell raised on both attempts.
        ConfigError: If the ray backend is asked for and Ray is not installed.
    """
    names = [job.name for job in jobs]
    assert len(set(names)) == len(names), f"cell names repeat: {names}"
    for index, job in enumerate(jobs):
        assert set(job.after) <= set(names[:index]), f"cell {job.name} needs {job.after}, not all earlier cells"
    schedule = Schedule(jobs, Reporter(jobs, progress))
    if config.backend == "processes":
        from mopo.experiments.cell_processes import run_in_processes  # it builds on this module

        run_in_processes(schedule, config)
    elif config.backend == "ray":
        _run_ray(schedule, config)
    else:
        _run_local(schedule)
    if schedule.failures:
        raise CellsFailedError(schedule.failures)
    return [schedule.records[name] for name in names]


class Reporter:
    """The progress updates of the cells, tagged with ``cell``, ``cells`` and the job's ``info``."""

    def __init__(self, jobs: Sequence[CellJob], progress: ProgressCallback | None) -> None:
        self.index = {job.name: index for index, job in enumerate(jobs)}
        self.total = len(jobs)
        self.progress = progress

    def tagged(self, job: CellJob) -> ProgressCallback | None:
        if self.progress is None:
            return None
        tags = {"cell": self.index[job.name], "cells": self.total, **job.info}
        progress = self.progress
        return lambda update: progress({**tags, **update})

    def status(self, job: CellJob, status: str) -> None:
        callback = self.tagged(job)
        if callback is not None:
            callback({"status": status})


class Schedule:
    """The cells of one grid run as every backend sees them: which may start next, the records of the finished
    ones, the errors of the failed ones, and the reports of both."""

    def __init__(self, jobs: Sequence[CellJob], reporter: Reporter) -> None:
        self.waiting = list(jobs)
        self.reporter = reporter
        self.records: dict[str, dict[str, Any]] = {}
        self.failures: dict[str, BaseException] = {}

    def next_ready(self) -> CellJob | None:
        """Takes the first waiting cell whose prerequisites all finished; a waiting cell whose prerequisite failed
        fails on the way (reported). None while no waiting cell may start."""
        for job in list(self.waiting):
            failed = [name for name in job.after if name in self.failures]
            if failed:
                self.waiting.remove(job)
                self.failures[job.name] = PrerequisiteFailedError(f"not run: it needs cell {failed[0]}, which failed")
                self.reporter.status(job, f"failed: {one_line(self.failures[job.name])}")
            elif all(name in self.records for name in job.after):
                self.waiting.remove(job)
                return job
        return None

    def finished(self, job: CellJob, record: dict[str, Any]) -> None:
        """Records a cell's result."""
        self.records[job.name] = record
        self.reporter.status(job, "done")

    def failed(self, job: CellJob, attempt: int, error: BaseException) -> bool:
        """Reports a cell's error; True if the cell gets another attempt, else the error is its failure."""
        retry = attempt < ATTEMPTS
        self.reporter.status(job, f"retrying after {one_line(error)}" if retry else f"failed: {one_line(error)}")
        if not retry:
            self.failures[job.name] = error
        return retry


def _run_local(schedule: Schedule) -> None:
    while (job := schedule.next_ready()) is not None:
        for attempt in range(1, ATTEMPTS + 1):
            schedule.reporter.status(job, "running")
            try:
                record = job.fn(*job.args, progress=schedule.reporter.tagged(job))
            except Exception as error:  # a failed cell must not lose the others; KeyboardInterrupt still stops
                if schedule.failed(job, attempt, error):
                    continue
                break
            schedule.finished(job, record)
            break


def cell_threads(config: CellsConfig) -> int:
    """The torch threads of a cell away from this process: ``cell_cpus`` rounded down, at least 1."""
    return max(1, int(config.cell_cpus))


def remote_cell(
    fn: CellFunction, args: tuple[Any, ...], threads: int, cwd: str, progress: ProgressCallback | None = None
) -> dict[str, Any]:
    """The body of a cell away from the command's process (a Ray task, a process of the processes backend): the
    command's working directory and the cell's torch threads, then ``fn``."""
    if not Path(cwd).is_dir():
        raise FileNotFoundError(
            f"the command's working directory {cwd} does not exist where the cell runs (a Ray node); run it from a "
            "folder on a filesystem shared by every node, at the same path"
        )
    os.chdir(cwd)  # relative run folders in the config mean the same folders as for the local backend
    torch.set_num_threads(threads)
    return fn(*args, progress=progress)


def _import_ray() -> Any:
    try:
        import ray
    except ImportError as error:
        raise ConfigError(
            "backend=ray needs Ray; install it with pip install 'mopo-wm[ray]' (or 'ray>=2.9'), or use "
            "backend=processes (nothing to install) or backend=local"
        ) from error
    return ray


def usable_cpus() -> int:
    """The cores this process may run on (its affinity where the OS has one, as under ``taskset``)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def _run_ray(schedule: Schedule, config: CellsConfig) -> None:
    ray = _import_ray()
    owned = not ray.is_initialized()
    if owned and config.ray_address is None:
        ray.init(num_cpus=usable_cpus(), include_dashboard=False)
    elif owned:
        ray.init(address=config.ray_address)
    try:
        # Ray retries a task once when its worker dies (max_retries); an exception is retried here, so that the
        # retry is reported and counted.
        task = ray.remote(remote_cell).options(
            num_cpus=config.cell_cpus, num_gpus=config.cell_gpus, max_retries=1, retry_exceptions=False
        )
        threads, cwd = cell_threads(config), os.getcwd()
        pending: dict[Any, tuple[CellJob, int]] = {}
        while True:
            while (job := schedule.next_ready()) is not None:  # Ray queues what its resources cannot start yet
                pending[task.remote(job.fn, job.args, threads, cwd)] = (job, 1)
                schedule.reporter.status(job, "queued")
            if not pending:
                return
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            job, attempt = pending.pop(ref)
            try:
                record = ray.get(ref)
            except ray.exceptions.RayError as error:
                cause = getattr(error, "cause", None) or error  # a task's exception, as the cell raised it
                if schedule.failed(job, attempt, cause):
                    pending[task.remote(job.fn, job.args, threads, cwd)] = (job, attempt + 1)
                continue
            schedule.finished(job, record)
    finally:
        if owned:
            ray.shutdown()
