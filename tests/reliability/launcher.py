"""Real ``mopo`` commands started in milliseconds: a fork server that imported the package once.

A kill test restarts its command dozens of times, and ``python -m mopo.cli.main`` spends 8 to 12 s of a 2-core CI
machine importing torch, rsl-rl, MuJoCo, ONNX and matplotlib before it does anything. The server
(``python -m tests.reliability.launcher``, started by :class:`Launcher`) imports them once and forks one child per
command. Each child is a real OS process with its own PID that runs ``mopo.cli.main(args)`` with its output in a log
file and exits as ``mopo`` exits (``SystemExit``, atexit handlers, buffers flushed); its exit code, or the signal
that killed it, comes back. SIGKILL hits it as it would hit ``mopo``: nothing of it runs any more, its locks die
with it. The only differences from a fresh interpreter: the modules are imported already (importing them draws no
random number, starts no thread and opens no file of a run), and their objects are frozen out of the garbage
collector's reach (:func:`gc.freeze`), which spares each child seconds of collecting them at its exit.
``test_interrupted_runs.py`` and ``test_interrupted_policy.py`` kill ``python -m mopo.cli.main`` itself.

The protocol is one JSON object per line: the server reads requests on stdin and answers on the stdout it had at
start (the children and any stray print write elsewhere):

- ``{"start": [args...], "log": path, "stacks": path or null}`` -> ``{"pid": pid}``;
- ``{"poll": pid}`` -> ``{"returncode": code, "cpu_s": seconds}``: None while it runs, the exit code, or -signal
  when killed (it is reaped then, so ask once it ended); the CPU seconds of all children reaped so far.
"""

from __future__ import annotations

import faulthandler
import gc
import json
import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import IO, Any

ROOT = Path(__file__).resolve().parents[2]
PRELOADED = (
    "torch",
    "rsl_rl.runners",
    "mujoco",
    "gymnasium",
    "onnx",
    "onnxscript",
    "torch.onnx",
    "matplotlib.pyplot",
    "mopo.cli.main",
    "mopo.policy.train",
    "mopo.experiments.sweep",
    "mopo.experiments.pipeline",
    "mopo.policy.evaluate",
    "worldmodel.training.trainer",
    "envs.collection.collect",
)
"""What the server imports before its first fork (what the commands import, lazily or not)."""
START_TIMEOUT = 180.0
"""Seconds the server may take to import everything on a loaded machine."""


class Launcher:
    """The client of a fork server (module docstring); ``close`` stops the server (its children are the caller's
    to end).

    Args:
        log: Where the server's own stderr goes.
    """

    def __init__(self, log: Path) -> None:
        env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
        self._log = log.open("ab")
        self._server = subprocess.Popen(
            [sys.executable, "-m", "tests.reliability.launcher"],
            cwd=ROOT,
            env=env,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._log,
            text=True,
        )
        self.cpu_seconds = 0.0
        """CPU seconds (user and system) of the children reaped so far."""
        ready = self._read(START_TIMEOUT)
        if ready != {"ready": True}:
            raise RuntimeError(f"the fork server did not start ({ready}); see {log}")

    def start(self, args: list[str], log: Path, stacks: Path | None = None) -> int:
        """Starts ``mopo <args>`` with its stdout and stderr appended to ``log``; returns its PID. With ``stacks``, a
        SIGUSR1 makes the process write its Python stacks there (:func:`faulthandler.register`) and go on."""
        return int(self._ask({"start": args, "log": str(log), "stacks": str(stacks) if stacks else None})["pid"])

    def returncode(self, pid: int) -> int | None:
        """None while ``pid`` runs, else its exit code or -signal (ask once it ended: it is reaped then)."""
        answer = self._ask({"poll": pid})
        self.cpu_seconds = float(answer["cpu_s"])
        return answer["returncode"]

    def wait(self, pid: int, timeout: float) -> int:
        """Waits for ``pid`` to end; returns its exit code or -signal.

        Raises:
            TimeoutError: If it still runs after ``timeout`` seconds (it is killed and reaped then).
        """
        deadline = time.monotonic() + timeout
        while (code := self.returncode(pid)) is None:
            if time.monotonic() > deadline:
                os.kill(pid, signal.SIGKILL)
                while self.returncode(pid) is None:
                    time.sleep(0.001)
                raise TimeoutError(f"process {pid} still ran after {timeout:.0f} s")
            time.sleep(0.002)
        return code

    def close(self) -> None:
        if self._server.stdin is not None:
            self._server.stdin.close()
        try:
            self._server.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self._server.kill()
            self._server.wait(timeout=30)
        self._log.close()

    def _ask(self, request: dict[str, Any]) -> dict[str, Any]:
        assert self._server.stdin is not None
        self._server.stdin.write(json.dumps(request) + "\n")
        self._server.stdin.flush()
        return self._read(30.0)

    def _read(self, timeout: float) -> dict[str, Any]:
        assert self._server.stdout is not None
        line = self._server.stdout.readline()  # the server answers every request at once; it died if empty
        if not line:
            code = self._server.wait(timeout=timeout)
            raise RuntimeError(f"the fork server ended (exit {code})")
        return json.loads(line)


def serve(requests: IO[str], answers: IO[str]) -> None:
    """The server loop (module docstring); returns when ``requests`` closes."""
    for line in requests:
        request = json.loads(line)
        if "start" in request:
            stacks = Path(request["stacks"]) if request["stacks"] else None
            answers.write(json.dumps({"pid": _fork(request["start"], Path(request["log"]), stacks)}) + "\n")
        else:
            code = _returncode(int(request["poll"]))
            answers.write(json.dumps({"returncode": code, "cpu_s": _CPU_SECONDS[0]}) + "\n")
        answers.flush()


def _returncode(pid: int) -> int | None:
    done, status, usage = os.wait4(pid, os.WNOHANG)
    if done == 0:
        return None
    _CPU_SECONDS[0] += usage.ru_utime + usage.ru_stime
    return -os.WTERMSIG(status) if os.WIFSIGNALED(status) else os.WEXITSTATUS(status)


_CPU_SECONDS = [0.0]
"""CPU seconds of the children reaped so far."""


def _fork(args: list[str], log: Path, stacks: Path | None) -> int:
    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid:
        return pid
    # The child: output to the log, no stdin, then the command, exiting as the interpreter would after it.
    out = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    os.dup2(out, 1)
    os.dup2(out, 2)
    os.dup2(os.open(os.devnull, os.O_RDONLY), 0)
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))  # a fault (kill_harness.ENDED_BY_THE_STACK_REQUEST): no core file
    if stacks is not None:
        # A C-level handler (SA_RESTART: an interrupted system call resumes): no Python code runs in it.
        faulthandler.register(signal.SIGUSR1, file=stacks.open("a"), all_threads=True)
    from mopo.cli.main import main

    sys.argv = ["mopo", *args]
    raise SystemExit(main(args))


if __name__ == "__main__":
    import importlib

    answers = os.fdopen(os.dup(1), "w")  # the protocol keeps the server's stdout; stray prints go to stderr
    os.dup2(2, 1)
    for module in PRELOADED:
        importlib.import_module(module)
    # The imported modules' objects out of the collector's reach: a child's collections, and the one at its exit,
    # walk only what the command made (gc.freeze is meant for this, before forks).
    gc.freeze()
    answers.write(json.dumps({"ready": True}) + "\n")
    answers.flush()
    serve(sys.stdin, answers)
