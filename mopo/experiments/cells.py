"""The engine of grids of cells (``mopo sweep``, ``mopo compare``): one after another here, or as Ray tasks.

A cell is one call of a module-level cell function (:func:`mopo.experiments.sweep.run_cell`,
:func:`mopo.experiments.compare.run_cell`) that writes its own run folder and ``cell.json`` and returns its record; a
finished cell is read back from its ``cell.json`` by the same function. The ``local`` backend calls it in this process;
the ``ray`` backend runs the very same call as a Ray task (``ray.remote(num_cpus=cell_cpus, num_gpus=cell_gpus)``) on
this machine or on a cluster, so the folders on a shared filesystem are the same either way and a grid interrupted under
one backend resumes under the other. Either backend retries a cell that raised once, goes on with the others, reports
each cell as it starts, finishes or fails, and ends with :class:`CellsFailedError` naming the cells that failed twice.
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

Backend = Literal["local", "ray"]
ProgressCallback = Callable[[dict[str, Any]], None]
CellFunction = Callable[..., dict[str, Any]]
"""``fn(*job.args, progress=callback) -> record``; module-level, so that Ray pickles it by reference."""

ATTEMPTS = 2
"""Runs of a cell that raises before it counts as failed: the first and one retry."""


@dataclass
class CellsConfig:
    """Where the cells of a grid run: the keys ``backend``, ``ray_address``, ``cell_cpus``, ``cell_gpus`` of the
    configs that subclass it (:class:`~mopo.experiments.sweep.SweepConfig`,
    :class:`~mopo.experiments.compare.CompareConfig`)."""

    backend: Backend = "local"
    """``local``: the cells one after another in this process; ``ray``: every cell a Ray task, as many at a time as
    the Ray instance's CPUs and GPUs allow."""
    ray_address: str | None = None
    """Ray cluster to connect to (``auto``: the one this node belongs to, or ``ray://<head>:10001``); None starts a
    Ray instance on this machine's cores for the command. The run folders must be on a filesystem every node
    shares, at the same path (relative paths are taken from this command's working directory)."""
    cell_cpus: float = bounded(1.0, low=0, open_low=True)
    """CPUs Ray reserves for each cell; its torch threads are this, rounded down, at least 1 (ray backend only)."""
    cell_gpus: float = bounded(0.0, low=0)
    """GPUs Ray reserves for each cell (0.5: two cells share one GPU); with 0 set ``device=cpu`` (ray backend only)."""

    def __post_init__(self) -> None:
        check_ranges(self)


@dataclass(frozen=True)
class CellJob:
    """One cell of a grid.

    Attributes:
        name: Unique name of the cell (its folder), used in failure messages.
        info: Its progress tags (``{"lambda": 0.5, "seed": 1}``, ``{"variant": "adaptive", "seed": 0}``).
        args: Positional arguments of the cell function (picklable for the ray backend).
    """

    name: str
    info: dict[str, Any]
    args: tuple[Any, ...]


class CellsFailedError(RuntimeError):
    """Cells that raised on both attempts; every other cell finished and wrote its ``cell.json``.

    Attributes:
        failures: The error of each failed cell, by cell name.
    """

    def __init__(self, failures: dict[str, BaseException]) -> None:
        self.failures = failures
        name, first = next(iter(failures.items()))
        super().__init__(
            f"{len(failures)} cell(s) failed twice (run and retry): {name_some(list(failures))} ({name}: "
            f"{_one_line(first)}); the other cells finished; fix the cause and rerun the same command to run only "
            "the unfinished cells"
        )


def _one_line(error: BaseException) -> str:
    return f"{type(error).__name__}: {error}".splitlines()[0]


def run_cells(
    jobs: Sequence[CellJob],
    fn: CellFunction,
    config: CellsConfig,
    progress: ProgressCallback | None = None,
) -> list[dict[str, Any]]:
    """Runs ``fn`` for every job on ``config.backend``; returns the records in the order of ``jobs``.

    Progress updates are the job's ``info`` with ``cell``, ``cells`` and a ``status`` (``running``, ``queued``,
    ``done``, ``retrying after ...``, ``failed: ...``); the local backend also passes the cell's own updates on,
    tagged the same way.

    Raises:
        CellsFailedError: After all the other cells finished, if some cell raised on both attempts.
        ConfigError: If the ray backend is asked for and Ray is not installed.
    """
    names = [job.name for job in jobs]
    assert len(set(names)) == len(names), f"cell names repeat: {names}"
    run = _run_ray if config.backend == "ray" else _run_local
    records, failures = run(list(jobs), fn, config, _Reporter(jobs, progress))
    if failures:
        raise CellsFailedError(failures)
    return [records[name] for name in names]


class _Reporter:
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

    def outcome(self, job: CellJob, attempt: int, error: BaseException) -> bool:
        """Reports a cell's error; True if the cell gets another attempt."""
        text = _one_line(error)
        retry = attempt < ATTEMPTS
        self.status(job, f"retrying after {text}" if retry else f"failed: {text}")
        return retry


Outcome = tuple[dict[str, dict[str, Any]], dict[str, BaseException]]


def _run_local(jobs: list[CellJob], fn: CellFunction, config: CellsConfig, reporter: _Reporter) -> Outcome:
    records: dict[str, dict[str, Any]] = {}
    failures: dict[str, BaseException] = {}
    for job in jobs:
        for attempt in range(1, ATTEMPTS + 1):
            reporter.status(job, "running")
            try:
                records[job.name] = fn(*job.args, progress=reporter.tagged(job))
            except Exception as error:  # a failed cell must not lose the others; KeyboardInterrupt still stops
                if not reporter.outcome(job, attempt, error):
                    failures[job.name] = error
                continue
            reporter.status(job, "done")
            break
    return records, failures


def remote_cell(fn: CellFunction, args: tuple[Any, ...], threads: int, cwd: str) -> dict[str, Any]:
    """The body of a cell's Ray task: the driver's working directory and the cell's torch threads, then ``fn``."""
    if not Path(cwd).is_dir():
        raise FileNotFoundError(
            f"the command's working directory {cwd} does not exist on this Ray node; run it from a folder on a "
            "filesystem shared by every node, at the same path"
        )
    os.chdir(cwd)  # relative run folders in the config mean the same folders as for the local backend
    torch.set_num_threads(threads)
    return fn(*args, progress=None)


def _import_ray() -> Any:
    try:
        import ray
    except ImportError as error:
        raise ConfigError(
            "backend=ray needs Ray; install it with pip install 'mopo-wm[ray]' (or 'ray>=2.9'), or use backend=local"
        ) from error
    return ray


def _usable_cpus() -> int:
    """The cores this process may run on (its affinity where the OS has one, as under ``taskset``)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def _run_ray(jobs: list[CellJob], fn: CellFunction, config: CellsConfig, reporter: _Reporter) -> Outcome:
    ray = _import_ray()
    owned = not ray.is_initialized()
    if owned and config.ray_address is None:
        ray.init(num_cpus=_usable_cpus(), include_dashboard=False)
    elif owned:
        ray.init(address=config.ray_address)
    try:
        # Ray retries a task once when its worker dies (max_retries); an exception is retried here, so that the
        # retry is reported and counted.
        task = ray.remote(remote_cell).options(
            num_cpus=config.cell_cpus, num_gpus=config.cell_gpus, max_retries=1, retry_exceptions=False
        )
        threads, cwd = max(1, int(config.cell_cpus)), os.getcwd()
        pending = {task.remote(fn, job.args, threads, cwd): (job, 1) for job in jobs}
        for job in jobs:
            reporter.status(job, "queued")
        records: dict[str, dict[str, Any]] = {}
        failures: dict[str, BaseException] = {}
        while pending:
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            job, attempt = pending.pop(ref)
            try:
                records[job.name] = ray.get(ref)
            except ray.exceptions.RayError as error:
                cause = getattr(error, "cause", None) or error  # a task's exception, as the cell raised it
                if reporter.outcome(job, attempt, cause):
                    pending[task.remote(fn, job.args, threads, cwd)] = (job, attempt + 1)
                else:
                    failures[job.name] = cause
                continue
            reporter.status(job, "done")
        return records, failures
    finally:
        if owned:
            ray.shutdown()
