"""Atomic writes: the file appears whole or not at all, with a plain file's permissions, and no temporary is left;
a torch.save that cannot write (a full disk) is the write's OSError, naming the file."""

from __future__ import annotations

import errno
import json
import os
import random
import resource
import shutil
import signal
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from worldmodel.base.io import (
    atomic_torch_save,
    atomic_write,
    atomic_write_text,
    global_generator_states,
    restore_global_generator_states,
    seed_everything,
)
from worldmodel.base.safe_load import load_weights_only

ROOT = Path(__file__).resolve().parents[2]

# Saves a small tensor, then one of 400 kB over it (argv: the file); prints the error and what the folder holds.
_SAVE_TOO_MUCH = """
import json, os, sys, torch
from worldmodel.base.io import atomic_torch_save
path = sys.argv[1]
atomic_torch_save(path, torch.zeros(10))
try:
    atomic_torch_save(path, torch.zeros(100_000))
except OSError as error:
    kept = torch.load(path, weights_only=True)
    print(json.dumps([error.errno, error.filename, sorted(os.listdir(os.path.dirname(path))), len(kept)]))
"""


def test_atomic_write_gives_the_permissions_of_a_plain_file(tmp_path: Path) -> None:
    previous = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "a.json", "{}")
        (tmp_path / "plain.json").write_text("{}")
        os.umask(0o077)
        atomic_write_text(tmp_path / "b.json", "{}")
    finally:
        os.umask(previous)
    assert stat.S_IMODE((tmp_path / "a.json").stat().st_mode) == 0o644
    assert stat.S_IMODE((tmp_path / "a.json").stat().st_mode) == stat.S_IMODE((tmp_path / "plain.json").stat().st_mode)
    assert stat.S_IMODE((tmp_path / "b.json").stat().st_mode) == 0o600  # a stricter umask is respected


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path: Path) -> None:
    target = atomic_write_text(tmp_path / "out.txt", "old")

    def fail(tmp: Path) -> None:
        tmp.write_text("half")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        atomic_write(target, fail)
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]


def _private_mount_works() -> bool:
    """Whether this process may mount a tmpfs in a private mount namespace (root with CAP_SYS_ADMIN)."""
    if shutil.which("unshare") is None or os.geteuid() != 0:
        return False
    probe = subprocess.run(["unshare", "-m", "sh", "-c", "mount -t tmpfs -o size=4k tmpfs /mnt"], capture_output=True)
    return probe.returncode == 0


def _failed_save(path: Path, prefix: tuple[str, ...] = (), limit_file_size: bool = False) -> list:
    """Runs :data:`_SAVE_TOO_MUCH` in a subprocess (after ``prefix``, e.g. ``unshare``) and returns its line."""

    def limit() -> None:  # in the child, before exec: an ignored signal stays ignored across exec
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (16384, resource.RLIM_INFINITY))

    done = subprocess.run(
        [*prefix, sys.executable, "-c", _SAVE_TOO_MUCH, str(path)],
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"},
        capture_output=True,
        text=True,
        timeout=60,
        preexec_fn=limit if limit_file_size else None,
    )
    assert done.returncode == 0 and done.stdout, done.stderr
    return json.loads(done.stdout)


@pytest.mark.skipif(not _private_mount_works(), reason="no private tmpfs mount here (needs root)")
def test_a_torch_save_on_a_full_disk_is_an_enospc_naming_the_file(tmp_path: Path) -> None:
    """A real 16 KiB tmpfs: torch.save's bare RuntimeError becomes the write's ENOSPC; the old file is kept."""
    folder = tmp_path / "small"
    folder.mkdir()
    path = folder / "checkpoint.pt"
    mount = ("unshare", "-m", "sh", "-c", f'mount -t tmpfs -o size=16k tmpfs "{folder}" && exec "$0" "$@"')
    assert _failed_save(path, mount) == [errno.ENOSPC, str(path), ["checkpoint.pt"], 10]


def test_a_torch_save_over_the_file_size_limit_is_the_writes_oserror(tmp_path: Path) -> None:
    """Without root: a 16 KiB RLIMIT_FSIZE fails the write the same way (EFBIG instead of ENOSPC)."""
    path = tmp_path / "checkpoint.pt"
    assert _failed_save(path, limit_file_size=True) == [errno.EFBIG, str(path), ["checkpoint.pt"], 10]


def test_a_runtime_error_that_is_not_a_write_passes_unchanged(tmp_path: Path) -> None:
    class Unpicklable:
        def __reduce__(self):
            raise RuntimeError("cannot pickle this")

    target = tmp_path / "state.pt"
    atomic_torch_save(target, {"w": torch.ones(3)})
    with pytest.raises(RuntimeError, match="cannot pickle this"):
        atomic_torch_save(target, {"w": Unpicklable()})
    assert torch.equal(torch.load(target, weights_only=True)["w"], torch.ones(3))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["state.pt"]


def test_a_lock_taken_over_from_a_dead_writer_removes_its_half_written_temporaries(tmp_path: Path) -> None:
    from worldmodel.base.lock import LOCK_FILE, FolderLock

    run = tmp_path / "run"
    (run / "exported" / ".export.k3j2").mkdir(parents=True)
    left = [run / ".checkpoint.pt.a1b2c3.tmp", run / "exported" / ".policy.json.x9y8.tmp"]
    kept = [run / "checkpoint.pt", run / "metrics.jsonl", run / "exported" / "policy.pt", run / ".lock_notes"]
    for path in [*left, *kept, run / "exported" / ".export.k3j2" / "policy.onnx"]:
        path.write_text("x")
    (run / LOCK_FILE).write_text("999999 train-policy\n")  # a holder killed with SIGKILL leaves its PID, no flock
    with FolderLock(run, "train-policy") as lock:
        assert lock.stale_pid == 999999
    assert not any(path.exists() for path in left) and not (run / "exported" / ".export.k3j2").exists()
    assert all(path.read_text() == "x" for path in kept)
    # a live writer's temporaries are left alone: a lock that was free (no dead holder) removes nothing
    again = run / ".metrics.jsonl.z1.tmp"
    again.write_text("x")
    with FolderLock(run, "train-policy") as lock:
        assert lock.stale_pid is None
    assert again.exists()


def draws() -> tuple[float, float, float, float]:
    """One draw from each generator seed_everything seeds (a Gaussian too: NumPy caches its second one)."""
    return random.random(), float(np.random.rand()), float(np.random.randn()), float(torch.rand(()))


def test_the_global_generators_continue_from_a_weights_only_file(tmp_path: Path) -> None:
    seed_everything(3)
    draws()
    atomic_torch_save(tmp_path / "states.pt", global_generator_states())
    expected = [draws() for _ in range(3)]
    seed_everything(4)  # elsewhere, as a resumed process would be
    restore_global_generator_states(load_weights_only(tmp_path / "states.pt", "generator states", "test"))
    assert [draws() for _ in range(3)] == expected
