"""Small shared utilities for artifacts: atomic writes, provenance, seeding and device choice.

Every artifact the package writes (dataset, world model, policy, report) goes through
:func:`atomic_write_bytes` / :func:`atomic_torch_save` so that a failed or interrupted run never leaves
a half-written file in place of a good one, and records :func:`provenance` (config, versions, seed).
"""

from __future__ import annotations

import json
import os
import platform
import random
import shutil
import tempfile
from collections.abc import Callable
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import torch

_TRACKED_PACKAGES = ("mopo-wm", "torch", "rsl-rl-lib", "gymnasium", "mujoco", "numpy", "tensordict")


def atomic_write(path: str | Path, write: Callable[[Path], None]) -> Path:
    """Writes ``path`` by calling ``write(tmp_path)`` on a temporary file beside it, then renaming it.

    The rename is atomic on POSIX file systems, so readers see either the old file or the new one. The file gets
    the permissions a plain ``open`` would give it (0666 less the umask): ``mkstemp``'s 0600 would hide exported
    datasets, checkpoints and policies from the other users of a shared machine.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=TEMPORARY_SUFFIX, dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        write(tmp_path)
        os.chmod(tmp_path, 0o666 & ~_current_umask())
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()
    return path


TEMPORARY_SUFFIX = ".tmp"
""":func:`atomic_write`'s temporaries are ``.<name>.<random>.tmp`` beside their target."""
EXPORT_BUILD_PREFIX = ".export."
"""A policy export builds its files in a ``.export.<random>/`` folder beside them (``mopo/policy/policy_file.py``)."""


def remove_stale_temporaries(folder: str | Path) -> list[Path]:
    """Removes what writers killed mid-write left in ``folder`` and its direct subfolders: :func:`atomic_write`
    temporaries and export build folders. Only safe while holding the folder's lock after its previous holder died
    (:class:`worldmodel.base.lock.FolderLock` calls it then), since a live writer's temporaries look the same.

    Returns:
        The removed paths.
    """
    folder = Path(folder)
    places = [folder, *(child for child in folder.iterdir() if child.is_dir() and not child.is_symlink())]
    removed = []
    for place in places:
        for path in place.iterdir():
            if path.name.startswith(".") and path.name.endswith(TEMPORARY_SUFFIX) and path.is_file():
                path.unlink()
            elif path.name.startswith(EXPORT_BUILD_PREFIX) and path.is_dir() and not path.is_symlink():
                shutil.rmtree(path)
            else:
                continue
            removed.append(path)
    return removed


def _current_umask() -> int:
    """The process's umask (reading it means setting it, so it is set straight back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Atomically writes ``text`` to ``path``."""
    return atomic_write(path, lambda tmp: tmp.write_text(text))


def atomic_write_json(path: str | Path, data: Any) -> Path:
    """Atomically writes ``data`` as indented JSON to ``path``."""
    return atomic_write_text(path, json.dumps(data, indent=2, sort_keys=False, default=str) + "\n")


def atomic_torch_save(path: str | Path, obj: Any) -> Path:
    """Atomically writes ``obj`` with :func:`torch.save`.

    torch reports a failed write (a full disk) as a RuntimeError that only says ``unexpected pos``; saving through a
    Python file keeps the write's own OSError as that RuntimeError's context, and it is raised instead, so a full
    disk reads as one. Any other RuntimeError passes unchanged.

    Raises:
        OSError: The write's error (e.g. ``ENOSPC``), naming ``path``.
    """

    def save(tmp: Path) -> None:
        try:
            with open(tmp, "wb") as file:
                torch.save(obj, file)
        except RuntimeError as error:
            write_error = error.__context__
            if not isinstance(write_error, OSError) or write_error.errno is None:
                raise
            raise OSError(write_error.errno, write_error.strerror, str(path)) from error

    return atomic_write(path, save)


def versions() -> dict[str, str]:
    """Versions of Python and the packages that shape results."""
    found = {"python": platform.python_version()}
    for name in _TRACKED_PACKAGES:
        try:
            found[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            found[name] = "not installed"
    return found


def provenance(config: dict[str, Any], seed: int | None = None) -> dict[str, Any]:
    """What made an artifact: its config (plain data), the seed, package versions and the time."""
    return {
        "config": config,
        "seed": seed,
        "versions": versions(),
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }


def seed_everything(seed: int) -> torch.Generator:
    """Seeds Python, NumPy and torch (CPU and CUDA) from one seed; returns a torch generator seeded alike."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)
    return torch.Generator().manual_seed(seed)


def global_generator_states() -> dict[str, Any]:
    """The states of the generators :func:`seed_everything` seeds, as tensors and plain data (a checkpoint can
    carry them and :func:`~worldmodel.base.safe_load.load_weights_only` reads them back): Python's and NumPy's global
    generators as lists of ints, torch's CPU generator and every CUDA one as byte tensors."""
    version, internal, gauss_next = random.getstate()
    _, keys, position, has_gauss, cached_gaussian = np.random.get_state()
    return {
        "python": {"version": version, "internal": list(internal), "gauss_next": gauss_next},
        "numpy": {"keys": keys.tolist(), "position": position, "has_gauss": has_gauss, "cached": cached_gaussian},
        "torch": torch.get_rng_state(),
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else None,
    }


def restore_global_generator_states(states: dict[str, Any]) -> None:
    """Continues every global generator from :func:`global_generator_states` (the CUDA ones only where CUDA is
    available); the tensors may have been loaded onto another device."""
    python, numpy = states["python"], states["numpy"]
    random.setstate((python["version"], tuple(python["internal"]), python["gauss_next"]))
    keys = np.asarray(numpy["keys"], dtype=np.uint32)
    np.random.set_state(("MT19937", keys, numpy["position"], numpy["has_gauss"], numpy["cached"]))
    torch.set_rng_state(states["torch"].cpu())
    if states["cuda"] is not None and torch.cuda.is_available():
        torch.cuda.set_rng_state_all([state.cpu() for state in states["cuda"]])


def resolve_device(device: str) -> torch.device:
    """``"auto"`` picks CUDA where present, else CPU; anything else is checked to exist.

    Raises:
        ValueError: If a CUDA device is asked for where none is available.
    """
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    resolved = torch.device(device)
    if resolved.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device {device!r} was asked for but CUDA is not available; use device=cpu or device=auto")
    return resolved
