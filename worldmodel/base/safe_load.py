"""Reading files written with ``torch.save`` as tensors and plain data only, so that no file can run code.

A ``torch.save`` file is a pickle, and a pickle may name any importable callable (``os.system``, ``Path.touch``) and
have it called while the file is read: ``torch.load(weights_only=False)`` of a file from elsewhere runs whatever it
holds. Every such file the package reads (world-model checkpoints, ``train-policy`` checkpoints, selection
candidates; rsl-rl's ``load`` too, which ``mopo.policy.runner.MopoRunner`` overrides) is read by
:func:`load_weights_only`: torch's weights-only unpickler, which builds tensors, numbers, strings, ``None`` and dicts,
lists and tuples of them, and refuses any other global before calling it. The package's writers store nothing else
(configs as dicts of plain types, versions as strings, RNG states as tensors), and so did those of earlier versions, so
no global is allow-listed beyond torch's own: one that a writer truly needed would be named here, in one place.

Exported TorchScript policies are another format, read by ``torch.jit.load``
(:func:`mopo.policy.policy_file.load_policy`), which trusts the file's scripted code (README, "Security").

This is a module of its own rather than part of :mod:`worldmodel.base.io` (writing artifacts): what a reader trusts is
one decision that every loader shares, and it should be read in one place.
"""

from __future__ import annotations

import pickle
import re
from pathlib import Path
from typing import Any

import torch

from worldmodel.base.errors import ConfigError, UnsafeFileError

# What torch's weights-only unpickler names when a file refers to a global it does not allow (torch 2.4 and later:
# "Unsupported global: GLOBAL os.system was not an allowed global by default", "... GLOBAL x whose module y is
# blocked"); any other unpickling error is a file that is not a pickle of plain data at all (random bytes, text).
_REFUSED_GLOBAL = re.compile(r"GLOBAL (\S+)")


def load_weights_only(path: str | Path, what: str, made_by: str, map_location: torch.device | str | None = None) -> Any:
    """The content of a ``torch.save`` file, read as tensors and plain data only (module docstring).

    Args:
        path: The file.
        what: What it should be, named in the errors (``world-model checkpoint``).
        made_by: The command that writes such files, named in the errors as the remedy (``mopo train-wm``).
        map_location: Where its tensors go (``torch.load``'s argument).

    Raises:
        UnsafeFileError: If it refers to code or objects other than tensors and plain data; nothing of it ran.
        ConfigError: If it cannot be read otherwise (truncated, random bytes, text, a TorchScript archive).
    """
    path = Path(path)
    try:
        return torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as error:
        refused = _REFUSED_GLOBAL.search(str(error))
        if refused is not None:
            raise UnsafeFileError(
                f"{what} {path} holds code or objects other than tensors and plain data (it names {refused.group(1)}), "
                f"so it was not loaded and nothing in it ran; use a file that mopo-wm wrote, or re-create it with "
                f"{made_by}"
            ) from None
        reason, cause = "not a pickle of tensors and plain data", error
    except Exception as error:  # torch raises many types for a damaged file
        reason, cause = " ".join(str(error).split())[:200], error
    raise ConfigError(
        f"{what} {path} cannot be read ({reason}); it may be truncated or not written by {made_by}"
    ) from cause
