"""How the CLI reports a failure in one line: output folders checked writable before any work, an OSError as the
file, the reason and what to do, an input error as its own message, anything else with its class."""

from __future__ import annotations

import errno
import os
import tempfile
from pathlib import Path

from mopo.experiments.cells import CellsFailedError
from worldmodel.base.errors import ConfigError, NonFiniteTrainingError

# What to do about an OSError, by its errno: the one-line message names the file (or the command's outputs) and this.
_OS_ADVICE = {
    errno.ENOSPC: "the disk is full: free space or choose another output folder, then rerun the same command "
    "(finished stages and checkpoints are kept)",
    errno.EDQUOT: "the disk quota is used up: free space or choose another output folder, then rerun the same command",
    errno.EACCES: "permission denied: make it writable (chmod u+w) or choose another output folder",
    errno.EPERM: "operation not permitted: check its permissions or choose another output folder",
    errno.EROFS: "the file system is read-only: choose an output folder on a writable one",
    errno.ENOENT: "no such file or folder: check the path",
    errno.ENOTDIR: "a part of the path is a file, not a folder: check the path",
    errno.EISDIR: "it is a folder where a file was expected: check the path",
}


def check_writable(key: str, path: str | Path) -> None:
    """Checks, before any work, that the output ``path`` (a folder or a file, existing or not) can be written: a
    probe file written and synced in the nearest existing folder on its way up, the one a writer creates it in.

    Raises:
        ConfigError: Naming ``key``, the folder and the reason, if that folder cannot be written (read-only,
            permissions, disk full).
    """
    folder = Path(path).absolute()
    while not folder.exists() and not folder.is_symlink():
        folder = folder.parent
    if not folder.is_dir():
        folder = folder.parent
    try:
        with tempfile.TemporaryFile(dir=folder) as probe:
            probe.write(b"0")
            probe.flush()
            os.fsync(probe.fileno())
    except OSError as error:
        advice = _OS_ADVICE.get(error.errno or 0, error.strerror or "")
        raise ConfigError(f"{key}={path}: cannot write into {folder} ({advice})") from error


def _os_error_line(error: OSError, outputs: dict[str, str]) -> str:
    """One line for an OSError raised by the system: the file (or, for a write that does not know its file, the
    command's outputs), the reason and what to do."""
    advice = _OS_ADVICE.get(error.errno or 0, "")
    reason = f"{error.strerror}; {advice}" if advice else str(error.strerror)
    if error.filename is not None:
        where = f"{error.filename}" + (f" -> {error.filename2}" if error.filename2 is not None else "")
    else:
        where = "writing " + (", ".join(f"{key}={path}" for key, path in outputs.items()) or "an output")
    return f"{where}: {reason}"


# Errors of the input (configs, files, folders) and of the run that the CLI reports as one line with exit code 2.
INPUT_ERRORS = (ValueError, OSError, NonFiniteTrainingError, CellsFailedError)


def error_line(error: Exception, outputs: dict[str, str] | None = None) -> str:
    """The one-line message of an error: a system OSError as :func:`_os_error_line`, an input error as its own
    message, anything else with its class and a pointer to ``--debug``; newlines of wrapped messages folded."""
    if isinstance(error, OSError) and error.errno is not None and error.strerror:
        text = _os_error_line(error, outputs or {})
    elif isinstance(error, INPUT_ERRORS):
        text = str(error)
    else:
        text = f"{type(error).__name__}: {error} (unexpected; rerun with --debug for the traceback)"
    return " ".join(text.split())
