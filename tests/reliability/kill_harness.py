"""Kills anywhere: a real command SIGKILLed at seeded random moments, rerun until it finishes, its artifacts compared
with those of an uninterrupted run (issue 21, item 2).

A command is described by its arguments and its :class:`Phase` list: what it does in order (set-up, training, after
a checkpoint, final evaluation, export, ...), each with a test on its output folder that says the phase was reached
(a metrics row, a checkpoint, a report, an export written by this run: :func:`fresh`, so that what a killed run
left does not count for its rerun). :func:`time_phases` runs the command uninterrupted,
polling those tests every 2 ms, and measures how many CPU seconds of the command each phase lasts (CPU time, so that
a loaded machine does not move the kill points). :func:`kill_plan` draws the kill points from a seed: ``kills``
points spread over the phases in their order, each a phase and a delay drawn uniformly within that phase's CPU
seconds. :func:`run_with_kills` then starts the command, waits until it reached the planned phase (or a later one:
a rerun that resumed past it) and used the delay's CPU time, SIGKILLs it, starts it again (it resumes from what it
left), and so on for every point, and finally lets it finish.
Where a kill really landed is read off the process itself: just before the SIGKILL a SIGUSR1 makes it dump its
Python stack (:mod:`faulthandler`, a C-level handler; the process goes on), and the command's :data:`Classify`
names the phase from the functions on it (``_export_selected``: the export; ``evaluate_policy``: a sweep cell's
final evaluation). A rerun that fails (any exit but 0 or the kill) fails the test.

:func:`kill_anywhere` does it all for a :class:`Command` whose uninterrupted run :func:`uninterrupted` made: the killed
runs, the comparison of what they left with the uninterrupted run's folder (:mod:`tests.reliability.run_comparison`)
and the tally (:func:`tally`: kill points per phase, where the kills landed, the runs, whether the folders agree).
"""

from __future__ import annotations

import json
import os
import random
import re
import resource
import shutil
import signal
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tests.reliability.launcher import Launcher
from tests.reliability.run_comparison import Rules, differences

POLL_SECONDS = 0.002
ENDED_BY_THE_STACK_REQUEST = (-signal.SIGUSR1, -signal.SIGSEGV)
"""How a process may end on the SIGUSR1 that asks for its stack, just before the SIGKILL: at its exit, after all its
work, when faulthandler is gone and the signal's default action ends it; or, rarely (once in the first hundred-odd
dumps, in the tokenizer loop of the ONNX exporter), when the dump reads a frame the interpreter is changing
(:mod:`faulthandler` reads frames from a signal handler) and faults. Either is the process ending at that moment
with no Python code run: a kill like the SIGKILL."""
FAULTED = "unknown (its stack dump faulted)"
"""The phase of a kill whose stack dump faulted (:data:`ENDED_BY_THE_STACK_REQUEST`)."""
CLOCK_TICKS = os.sysconf("SC_CLK_TCK")
"""Units of the CPU times in ``/proc/<pid>/stat`` per second (100 on Linux: 10 ms steps)."""
RUN_TIMEOUT = 600.0
"""Seconds one run of a tiny command may take on a loaded 2-core machine."""


@dataclass(frozen=True)
class Phase:
    """One stretch of a command's run.

    Attributes:
        name: What the command does in it (``export``).
        reached: ``reached(folder, since)``: True once the output folder shows the phase began in the run started
            at ``since`` (a file written at its start, :func:`fresh`).
    """

    name: str
    reached: Callable[[Path, int], bool]


Classify = Callable[[list[str], Path], str]
"""``classify(frames, folder) -> phase``: where a kill landed, from the function names on the killed process's stack
(innermost first, :func:`command_frames`) and its output folder."""


@dataclass(frozen=True)
class KillPoint:
    """Where a planned kill falls: ``delay`` CPU seconds of the command after the folder shows the ``phase``-th phase
    (or a later one) began."""

    phase: int
    delay: float


@dataclass
class KillRecord:
    """What :func:`run_with_kills` did: the phase each kill landed in, the runs started."""

    landed: list[str] = field(default_factory=list)
    """The phase each SIGKILL landed in, by its stack (one entry per kill of a live process)."""
    runs: int = 0
    """Runs started, the last one (which finished) included."""
    missed: list[KillPoint] = field(default_factory=list)
    """Planned points not used: the run finished before reaching the first of them (its phase was shorter than the
    delay, or passed between two polls)."""


def fresh(path: Path, since: int) -> bool:
    """``path`` exists and was last changed at or after ``since`` (ns, the file clock's: :func:`start_time`); a
    folder changes when a file is made, renamed into it or removed."""
    try:
        return path.stat().st_mtime_ns >= since
    except FileNotFoundError:
        return False


def start_time(marker: Path) -> int:
    """Now, on the clock file times are stamped with (the kernel's coarse clock, a few ms behind ``time.time_ns``):
    the time a file ``marker`` touched now gets."""
    marker.touch()
    return marker.stat().st_mtime_ns


def last_phase(phases: tuple[Phase, ...], folder: Path, since: int) -> int:
    """Index of the last phase the folder shows begun in the run started at ``since`` (the first phase, 0, always)."""
    return max([0, *(index for index, phase in enumerate(phases) if phase.reached(folder, since))])


def time_phases(launcher: Launcher, args: list[str], phases: tuple[Phase, ...], folder: Path, log: Path) -> list[float]:
    """Runs the command uninterrupted, polling the phases; returns how many CPU seconds of the command each lasted
    (the first from the start, the last until the exit). CPU time, not wall time: a loaded machine stretches the
    wall time of the same work, and the killed runs go on another day's load. A phase passed within one poll lasts 0.

    Raises:
        AssertionError: If the run does not exit 0 (its log's tail in the message).
    """
    began = [0.0] * len(phases)
    deadline, before, since = (
        time.monotonic() + RUN_TIMEOUT,
        launcher.cpu_seconds,
        start_time(log.with_suffix(".start")),
    )
    pid = launcher.start(args, log)
    seen, now = 0, 0.0
    while (code := launcher.returncode(pid)) is None:
        now = process_cpu_seconds(pid) or now
        reached = last_phase(phases, folder, since)
        for index in range(seen + 1, reached + 1):
            began[index] = now
        seen = max(seen, reached)
        assert time.monotonic() < deadline, f"the uninterrupted run took over {RUN_TIMEOUT} s"
        time.sleep(POLL_SECONDS)
    end = launcher.cpu_seconds - before  # the reaped process's own total
    assert code == 0, f"the uninterrupted run exited {code}: {_tail(log)}"
    for index in range(seen + 1, len(phases)):  # phases it passed between the last poll and the exit
        began[index] = end
    return [max(0.0, later - earlier) for earlier, later in zip(began, [*began[1:], end], strict=True)]


def process_cpu_seconds(pid: int) -> float | None:
    """CPU seconds (user and system) the process used so far, from ``/proc/<pid>/stat``; None once it is gone."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return None
    fields = stat[stat.rindex(")") + 2 :].split()  # after the command name, which may hold spaces
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS  # utime and stime, fields 14 and 15


def kill_plan(durations: list[float], kills: int, seed: int) -> list[KillPoint]:
    """``kills`` points spread evenly over the phases in their order (each phase gets ``kills / len(durations)``,
    earlier phases the remainder), each at a delay drawn uniformly within its phase's measured CPU seconds."""
    rng = random.Random(seed)
    phases = len(durations)
    return [
        KillPoint(phase, rng.uniform(0.0, durations[phase]))
        for phase in (point * phases // kills for point in range(kills))
    ]


def run_with_kills(
    launcher: Launcher,
    args: list[str],
    phases: tuple[Phase, ...],
    classify: Classify,
    folder: Path,
    plan: list[KillPoint],
    log: Path,
) -> KillRecord:
    """Runs the command once per kill point, SIGKILLs it there, and finally lets it finish (module docstring).

    Raises:
        AssertionError: If a run fails (an exit other than 0 or the kill's), or one runs past its timeout.
    """
    record = KillRecord()
    stacks = log.with_suffix(".stacks")
    for index, point in enumerate(plan):
        record.runs += 1
        since = start_time(log.with_suffix(".start"))
        pid = launcher.start(args, log, stacks)
        code = _wait_for_phase(launcher, pid, phases, point.phase, folder, since)
        if code is None:
            code = _wait_for_cpu(launcher, pid, (process_cpu_seconds(pid) or 0.0) + point.delay)
        if code is None:
            frames = _stack(pid, stacks)
            os.kill(pid, signal.SIGKILL)  # a process that ended meanwhile is a zombie until polled: no PID reuse
            code = launcher.wait(pid, 30.0)
            if code in (-signal.SIGKILL, *ENDED_BY_THE_STACK_REQUEST):
                faulted = code == -signal.SIGSEGV  # its dump is not to be trusted
                record.landed.append(FAULTED if faulted else classify(frames, folder))
                continue
        assert code == 0, f"run {record.runs} exited {code} before its kill point {point}: {_tail(log)}"
        record.missed = plan[index:]  # it finished: nothing left to kill
        return record
    record.runs += 1
    pid = launcher.start(args, log)
    code = launcher.wait(pid, RUN_TIMEOUT)
    assert code == 0, f"the last run, after {len(record.landed)} kills, exited {code}: {_tail(log)}"
    return record


def _stack(pid: int, stacks: Path) -> list[str]:
    """The function names on the stack of the process's command thread, innermost first, from the dump a SIGUSR1
    makes it write (tests/reliability/launcher.py); empty if it wrote none within a second."""
    before = stacks.stat().st_size if stacks.exists() else 0
    os.kill(pid, signal.SIGUSR1)
    deadline, size, steady = time.monotonic() + 1.0, before, 0
    while time.monotonic() < deadline and steady < 5:  # written at once; 5 polls without growth: complete
        time.sleep(POLL_SECONDS)
        current = stacks.stat().st_size if stacks.exists() else 0
        steady = steady + 1 if current == size and current > before else 0
        size = current
    with stacks.open() as file:
        file.seek(before)
        return command_frames(file.read())


def command_frames(dump: str) -> list[str]:
    """Function names of the thread that runs the command (its stack holds ``mopo/cli/main.py``), innermost first, from
    a :mod:`faulthandler` dump of all threads."""
    for thread in re.split(r"\n(?=(?:Current thread|Thread) 0x)", dump.strip()):
        if "mopo/cli/main.py" in thread:
            return re.findall(r"line \d+ in (\S+)", thread)
    return []


def innermost(frames: list[str], *names: str) -> str | None:
    """The first of ``names`` met walking ``frames`` from the innermost out; None if none is on the stack."""
    for frame in frames:
        if frame in names:
            return frame
    return None


def _wait_for_phase(
    launcher: Launcher, pid: int, phases: tuple[Phase, ...], phase: int, folder: Path, since: int
) -> int | None:
    """Polls until the folder shows the ``phase``-th phase or a later one began; returns None then, or the exit code
    if the run ended first."""
    deadline = time.monotonic() + RUN_TIMEOUT
    while last_phase(phases, folder, since) < phase:
        code = launcher.returncode(pid)
        if code is not None:
            return code
        assert time.monotonic() < deadline, f"no {phases[phase].name} after {RUN_TIMEOUT} s"
        time.sleep(POLL_SECONDS)
    return None


def _wait_for_cpu(launcher: Launcher, pid: int, cpu_seconds: float) -> int | None:
    """Polls until the process used ``cpu_seconds`` of CPU; returns None then, or its exit code if it ended first."""
    deadline = time.monotonic() + RUN_TIMEOUT
    while (code := launcher.returncode(pid)) is None:
        used = process_cpu_seconds(pid)
        if used is not None and used >= cpu_seconds:
            return None
        assert time.monotonic() < deadline, f"process {pid} used under {cpu_seconds:.1f} CPU s in {RUN_TIMEOUT} s"
        time.sleep(POLL_SECONDS)
    return code


def _tail(log: Path) -> str:
    return log.read_text(errors="replace")[-3000:] if log.exists() else "(no log)"


# ----------------------------------------------------------------------------------------------------------------
# a command's uninterrupted run, its killed runs and their tally
# ----------------------------------------------------------------------------------------------------------------

SERIES = 5
"""Killed runs per command at most: a run that finishes before its last kill points leaves them to a new run."""


@dataclass(frozen=True)
class Command:
    """A command run into ``folder``: its arguments, the phases its kills are planned over (:class:`Phase`), how a
    kill's stack names the phase it landed in (:data:`Classify`) and what the comparison of its folders leaves out
    beside the wall-clock readings (:class:`~tests.reliability.run_comparison.Rules`)."""

    name: str
    args: list[str]
    phases: tuple[Phase, ...]
    classify: Classify
    folder: Path
    rules: Rules = field(default_factory=Rules)


def uninterrupted(launcher: Launcher, command: Command, log: Path) -> tuple[Path, list[float]]:
    """Runs ``command`` once without a kill; moves its folder aside and returns where, with its phases' seconds."""
    durations = time_phases(launcher, command.args, command.phases, command.folder, log)
    reference = command.folder.with_name(f"{command.folder.name}_uninterrupted")
    command.folder.rename(reference)
    return reference, durations


def kill_anywhere(
    launcher: Launcher,
    command: Command,
    reference: Path,
    durations: list[float],
    kills: int,
    seed: int,
    logs: Path,
) -> dict[str, Any]:
    """Killed runs of ``command`` in its folder (their logs in ``logs``) until ``kills`` kills drawn from ``seed``
    landed (at most :data:`SERIES` runs), each compared with the uninterrupted one in ``reference``; returns the
    tally (:func:`tally`). A run that finishes before its next kill point (the rerun of that phase took less CPU
    than drawn) leaves the points it did not reach, their delays halved, to a fresh run.

    Raises:
        AssertionError: If a folder differs from the uninterrupted one, or fewer than ``kills`` kills landed.
    """
    start, cpu = time.monotonic(), cpu_seconds(launcher)
    plan = kill_plan(durations, kills, seed)
    planned = [command.phases[point.phase].name for point in plan]
    records: list[KillRecord] = []
    found: list[str] = []
    while plan and len(records) < SERIES:
        if records:
            shutil.rmtree(command.folder)
        log = logs / f"killed_{len(records)}.log"
        record = run_with_kills(launcher, command.args, command.phases, command.classify, command.folder, plan, log)
        records.append(record)
        found += differences(reference, command.folder, command.rules)
        plan = [KillPoint(point.phase, point.delay / 2) for point in record.missed]
    seconds, cpu = time.monotonic() - start, cpu_seconds(launcher) - cpu
    line = tally(command.name, seed, planned, records, not found, seconds, cpu, durations)
    assert not found, "\n".join(found[:20])
    assert line["kills"] >= kills, f"{line['kills']} kills landed in {SERIES} runs, {kills} wanted"
    return line


def cpu_seconds(launcher: Launcher) -> float:
    """CPU seconds of this process and of the commands the launcher ran so far."""
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime + launcher.cpu_seconds


def tally(
    command: str,
    seed: int,
    planned: list[str],
    records: list[KillRecord],
    identical: bool,
    seconds: float,
    cpu: float,
    durations: list[float],
) -> dict[str, Any]:
    """The numbers of a command's killed runs (``planned``: the phase of each kill point, by the folder; ``phases``:
    where each kill landed, by the killed process's stack); appended to ``MOPO_KILL_REPORT`` when set."""
    phases = Counter(name for record in records for name in record.landed)
    line = {
        "command": command,
        "kills": sum(phases.values()),
        "reruns_resumed": sum(phases.values()),  # each kill's rerun went on (a failed rerun fails the test first)
        "killed_runs": len(records),
        "runs_identical": len(records) if identical else 0,
        "planned": dict(Counter(planned)),
        "phases": dict(phases),
        "missed_points": [[point.phase, round(point.delay, 3)] for record in records for point in record.missed],
        "seed": seed,
        "phase_cpu_s": [round(duration, 2) for duration in durations],  # of the uninterrupted run
        "wall_s": round(seconds, 1),
        "cpu_s": round(cpu, 1),  # the killed runs and the comparisons, beside the uninterrupted run
    }
    report(line)
    return line


def report(line: dict[str, Any]) -> None:
    """Prints a test's numbers and appends them to ``MOPO_KILL_REPORT`` when set."""
    path = os.environ.get("MOPO_KILL_REPORT")
    if path:
        with open(path, "a") as file:
            file.write(json.dumps(line) + "\n")
    print(json.dumps(line))
