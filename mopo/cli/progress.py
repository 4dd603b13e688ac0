"""The progress display of every command: a tqdm bar in a terminal, plain lines on stderr otherwise (library code
never prints; it calls a progress callback, and the CLI feeds this)."""

from __future__ import annotations

import dataclasses
import math
import os
import sys
import time
from typing import Any

from tqdm import tqdm

from worldmodel.base.errors import ConfigError

PROGRESS_SECONDS = "MOPO_PROGRESS_SECONDS"
"""Environment variable: seconds between plain progress lines when stderr is not a terminal (default 10)."""

# Progress fields shown after the iteration, in this order: (key, format); a missing or non-finite value is left out.
_FIELDS = (
    ("status", "{}"),
    ("mean_return", "return {:.1f}"),
    ("transitions_per_second", "{:,.0f} tr/s"),
    ("world_model/rollout_length", "rollout length {:.1f}"),
    ("world_model/val_rmse_mean", "val RMSE {:.3f}"),
    ("imagination/episode_return", "imagined return {:.1f}"),
    ("sim/return", "sim return {:.1f}"),
)


def _elapsed(seconds: float) -> str:
    minutes, secs = divmod(int(seconds), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours}:{minutes:02d}:{secs:02d}" if hours else f"{minutes:02d}:{secs:02d}"


def _scope(info: dict[str, Any]) -> str | None:
    """``cell 2/6 (wm_fixed32_quick, seed 1)`` from a cell update of ``mopo sweep`` or ``mopo compare``."""
    if "cell" not in info:
        return None
    tags = [str(info["variant"])] if "variant" in info else []
    tags += [f"λ {info['lambda']:g}"] if "lambda" in info else []
    tags += [f"seed {info['seed']}"] if "seed" in info else []
    return f"cell {info['cell'] + 1}/{info['cells']}" + (f" ({', '.join(tags)})" if tags else "")


class Progress:
    """The progress display of every command, fed by library progress callbacks (library code never prints).

    In a terminal it is a tqdm bar. Without one (a pipe, a log file, CI) it writes plain lines to stderr: one when
    a stage, a cell or a training phase first shows, otherwise at most one every ``MOPO_PROGRESS_SECONDS`` (10 s)
    for each of them (cells that run at once take turns without a line per update), e.g. ``pipeline collect:
    iteration 10/66, return 3.2, 1,700 tr/s, 00:12 elapsed``.

    Args:
        command: The command's name, the start of every line.
    """

    def __init__(self, command: str) -> None:
        self.command = command
        self.start = time.monotonic()
        try:
            self.interval = float(os.environ.get(PROGRESS_SECONDS, "10"))
        except ValueError as error:
            raise ConfigError(f"{PROGRESS_SECONDS} must be a number of seconds, e.g. 10 or 0 (every update)") from error
        self.bar = tqdm(desc=command, unit="it", dynamic_ncols=True) if sys.stderr.isatty() else None
        self.stage: str | None = None
        self.scope: str | None = None
        self.last_line: dict[str, float] = {}  # when each label (command, stage, cell, phase) last printed a line
        self.pending: str | None = None

    def update(self, info: Any, stage: str | None = None) -> None:
        """Shows one update: a progress dict or dataclass instance (``iteration``, ``total``/``iterations``,
        ``phase``, the cell keys of a sweep or comparison, and the metrics in ``_FIELDS``); ``stage`` names a
        pipeline stage."""
        info = info if isinstance(info, dict) else dataclasses.asdict(info)
        if stage != self.stage:
            self.stage, self.scope = stage, None
        self.scope = _scope(info) or self.scope
        label = " ".join(part for part in (self.command, stage, self.scope, info.get("phase")) if part)
        done, total = info.get("iteration"), info.get("total", info.get("iterations"))
        parts = [f"iteration {done}/{total}"] if done is not None and total is not None else []
        for key, fmt in _FIELDS:
            value = info.get(key)
            if isinstance(value, str) or (isinstance(value, int | float) and math.isfinite(value)):
                parts.append(fmt.format(value))
        if self.bar is not None:
            self.bar.set_description_str(label, refresh=False)
            if total is not None:
                self.bar.total = total
            if done is not None:
                self.bar.n = done
            self.bar.set_postfix_str(", ".join(parts), refresh=False)
            self.bar.refresh()
            return
        now = time.monotonic()
        line = f"{label}: " + ", ".join([*parts, f"{_elapsed(now - self.start)} elapsed"])
        if now - self.last_line.get(label, -math.inf) >= self.interval:
            print(line, file=sys.stderr, flush=True)
            self.last_line[label], self.pending = now, None
        else:
            self.pending = line

    def note(self, text: str) -> None:
        """A message between updates (e.g. that a run resumes)."""
        if self.bar is not None:
            self.bar.write(text, file=sys.stderr)
        else:
            print(text, file=sys.stderr, flush=True)

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.bar is not None:
            self.bar.close()
        elif self.pending is not None:
            print(self.pending, file=sys.stderr, flush=True)
