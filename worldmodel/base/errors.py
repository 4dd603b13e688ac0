"""The package's error types that the CLI turns into one line (a config that does not fit its schema, a file that
would run code when loaded, a training run that became non-finite), and the finiteness check behind the last."""

from __future__ import annotations

import torch


class ConfigError(ValueError):
    """A user-supplied config (file, override or value) does not fit the schema."""


class UnsafeFileError(ConfigError):
    """A file read from disk names code or objects other than tensors and plain data; it was not loaded."""


class NonFiniteTrainingError(RuntimeError):
    """A loss or the parameters of a model in training became NaN or infinite; the run stopped before writing."""


def nonfinite_parameters(module: torch.nn.Module) -> list[str]:
    """Names of the parameters of ``module`` that hold a NaN or an infinity (one host synchronisation)."""
    named = list(module.named_parameters())
    if not named:
        return []
    finite = torch.stack([torch.isfinite(param).all() for _, param in named]).tolist()
    return [name for (name, _), ok in zip(named, finite, strict=True) if not ok]


def name_some(names: list[str], limit: int = 3) -> str:
    """``a, b, c and 4 more``: a short list for a one-line message."""
    shown = ", ".join(names[:limit])
    return shown if len(names) <= limit else f"{shown} and {len(names) - limit} more"
