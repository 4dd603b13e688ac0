"""Output folders of the writing commands: one writer per folder (``mopo sweep``, ``compare``, ``pipeline`` refuse a
second one naming its PID), nested locks on different folders, and one-line errors for a read-only folder (checked
before any work) and for a full disk (/dev/full, and a real full tmpfs where the machine allows a private mount)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from mopo.cli.main import main
from worldmodel.base.lock import FolderLock, FolderLockedError

ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
_HOLD = (
    "import sys, time; from worldmodel.base.lock import FolderLock\nwith FolderLock(sys.argv[1], 'test'):\n"
    "    print('held', flush=True); time.sleep(60)"
)


def one_line(capsys: pytest.CaptureFixture[str]) -> str:
    """The command's stderr, asserted to be exactly one line (no traceback)."""
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1, lines
    return lines[0]


@pytest.fixture
def files(tmp_path: Path) -> Path:
    """Config files that load (their content is never reached: the lock or the folder check refuses first)."""
    for name in ("wm.yaml", "stage.yaml"):
        (tmp_path / name).write_text("{}\n")
    return tmp_path


def command(name: str, out: Path, files: Path) -> list[str]:
    """``mopo <name>`` writing into ``out``."""
    return {
        "sweep": ["sweep", f"world_model={files / 'wm'}", f"sweep_dir={out}"],
        "compare": ["compare", f"variants=[{files / 'wm.yaml'}]", f"out={out}", "seeds=1"],
        "pipeline": [
            "pipeline",
            f"out={out}",
            f"collect={files / 'stage.yaml'}",
            f"sweep={files / 'stage.yaml'}",
            f"world_model={files / 'wm.yaml'}",
            "baseline_world_model=[]",
        ],
        "collect": ["collect", f"out_dir={out}"],
        "train-wm": ["train-wm", f"run_dir={out}", f"data.path={files / 'data'}"],
        "train-policy": ["train-policy", f"run_dir={out}", f"world_model={files / 'wm'}"],
    }[name]


@pytest.fixture
def holder(tmp_path: Path) -> Iterator[tuple[Path, int]]:
    """A real second process holding ``tmp_path/out``'s lock; yields the folder and its PID."""
    out = tmp_path / "out"
    child = subprocess.Popen([sys.executable, "-c", _HOLD, str(out)], stdout=subprocess.PIPE, text=True, env=ENV)
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == "held"
        yield out, child.pid
    finally:
        os.kill(child.pid, signal.SIGKILL)
        child.wait(timeout=10)


@pytest.mark.parametrize("name", ["sweep", "compare", "pipeline"])
def test_a_second_writer_is_refused_naming_the_holder(name: str, holder, files: Path, capsys) -> None:
    out, pid = holder
    assert main(command(name, out, files)) == 2
    assert f"{out} is in use by test (process {pid})" in one_line(capsys)
    assert sorted(path.name for path in out.iterdir()) == [".lock"]  # refused before its first write


def test_a_running_sweep_process_is_refused_by_a_second_one(files: Path, tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    with FolderLock(out, "sweep"):  # this process is the first sweep; the second is a real `mopo sweep`
        done = subprocess.run(
            [sys.executable, "-m", "mopo.cli.main", *command("sweep", out, files)],
            cwd=ROOT,
            env=ENV,
            capture_output=True,
            text=True,
            timeout=60,
        )
    assert done.returncode == 2
    assert done.stderr.splitlines() == [
        f"mopo sweep: error: {out} is in use by sweep (process {os.getpid()}) (lock file {out / '.lock'}); "
        "wait for it to finish or stop it"
    ]


def test_nested_locks_on_different_folders_do_not_block_and_the_same_folder_is_refused_at_once(tmp_path) -> None:
    """A pipeline holds its folder while each stage (collect, train-wm, sweep, its cells) holds its own."""
    with FolderLock(tmp_path / "out", "pipeline"), FolderLock(tmp_path / "out" / "sweep", "sweep"):
        with FolderLock(tmp_path / "out" / "sweep" / "cells" / "lambda_0_seed_0", "train-policy"):
            pass
        # flock is per open file, not per process: the same folder twice in one process is refused, not waited on
        with pytest.raises(FolderLockedError, match=rf"in use by pipeline \(process {os.getpid()}\)"):
            FolderLock(tmp_path / "out", "sweep").acquire()


# The writing commands and the key of their output folder.
WRITERS = {"collect": "out_dir", "train-wm": "run_dir", "train-policy": "run_dir", "sweep": "sweep_dir"}
WRITERS |= {"compare": "out", "pipeline": "out"}


@pytest.mark.skipif(os.geteuid() == 0, reason="root ignores file permissions (the read-only mount test covers root)")
@pytest.mark.parametrize("name", WRITERS)
def test_a_read_only_folder_is_one_line_before_any_work(name: str, files: Path, tmp_path: Path, capsys) -> None:
    folder = tmp_path / "read_only"
    folder.mkdir(mode=0o555)
    try:
        assert main(command(name, folder / "out", files)) == 2
        line = one_line(capsys)
    finally:
        folder.chmod(0o755)
    assert line.startswith(f"mopo {name}: error: {WRITERS[name]}={folder / 'out'}: cannot write into {folder} (perm")
    assert not any(folder.iterdir())


def _private_mount_works() -> bool:
    """Whether this process may mount a tmpfs in a private mount namespace (root with CAP_SYS_ADMIN)."""
    if shutil.which("unshare") is None or os.geteuid() != 0:
        return False
    probe = subprocess.run(["unshare", "-m", "sh", "-c", "mount -t tmpfs -o size=4k tmpfs /mnt"], capture_output=True)
    return probe.returncode == 0


needs_mount = pytest.mark.skipif(not _private_mount_works(), reason="no private tmpfs mount here (needs root)")

# Runs each command of argv lists (JSON in argv[1]) through mopo.cli.main.main, printing [exit code, stderr] per
# command.
_RUN_ALL = """
import contextlib, io, json, sys
from mopo.cli.main import main
results = []
for argv in json.loads(sys.argv[1]):
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        results.append([main(argv), err.getvalue()])
print(json.dumps(results))
"""


def run_on_tmpfs(mounts: dict[Path, str], commands: list[list[str]]) -> list[list[str]]:
    """The commands in one subprocess that sees a fresh tmpfs at each mount point (with its options, e.g. ``ro``);
    the mounts live in the subprocess's own mount namespace and vanish with it, even when it is killed. Returns
    each command's stderr lines, after asserting its exit code 2."""
    for mount in mounts:
        mount.mkdir(parents=True, exist_ok=True)
    script = " && ".join(f'mount -t tmpfs -o {options} tmpfs "{mount}"' for mount, options in mounts.items())
    shell = f'{script} && exec "$0" -c "$1" "$2"'
    done = subprocess.run(
        ["unshare", "-m", "sh", "-c", shell, sys.executable, _RUN_ALL, json.dumps(commands)],
        cwd=ROOT,
        env=ENV,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    results = json.loads(done.stdout)
    for argv, (code, err) in zip(commands, results, strict=True):
        assert code == 2, (argv, err)
    return [err.splitlines() for _, err in results]


DISK_FULL = (
    "No space left on device; the disk is full: free space or choose another output folder, then rerun the same "
    "command (finished stages and checkpoints are kept)"
)


@needs_mount
def test_a_read_only_file_system_and_a_disk_that_fills_up_are_one_line(files: Path, linear_data: Path, tmp_path):
    """Every writer on a read-only tmpfs is refused before any work; on a real 16 KiB tmpfs the start-up check
    passes (one byte fits) and the export's ~100 KiB do not."""
    read_only, small = tmp_path / "ro", tmp_path / "small"
    export = small / "linear.npz"
    commands = [command(name, read_only / "out", files) for name in WRITERS]
    commands.append(["export-dataset", f"dataset={linear_data}", f"path={export}"])
    *refused, full = run_on_tmpfs({read_only: "ro,size=64k", small: "size=16k"}, commands)
    for (name, key), lines in zip(WRITERS.items(), refused, strict=True):
        assert lines == [
            f"mopo {name}: error: {key}={read_only / 'out'}: cannot write into {read_only} (the file system is "
            "read-only: choose an output folder on a writable one)"
        ]
    assert full == [f"mopo export-dataset: error: writing path={export}: {DISK_FULL}"]


def test_a_full_disk_is_one_line_naming_the_output(linear_data: Path, tmp_path: Path, capsys) -> None:
    """/dev/full fails every write with ENOSPC: an export whose output file is a link to it."""
    target = tmp_path / "full.npz"
    target.symlink_to("/dev/full")
    assert main(["export-dataset", f"dataset={linear_data}", f"path={target}", "overwrite=true"]) == 2
    assert one_line(capsys) == f"mopo export-dataset: error: writing path={target}: {DISK_FULL}"


def test_debug_shows_the_traceback(files: Path, tmp_path: Path, holder) -> None:
    out, pid = holder
    with pytest.raises(FolderLockedError, match=f"process {pid}"):
        main(["sweep", "--debug", *command("sweep", out, files)[1:]])
