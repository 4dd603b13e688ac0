"""Running sums of paired values, for their correlation, relative error and means (``mopo reward-replay``).

A comparison of a replayed or predicted quantity x with its reference y over millions of rows keeps eight float64
sums instead of the rows: n, Σx, Σy, Σx², Σy², Σxy, Σ|x − y| and Σ|y|. From them :meth:`PairedSums.summary` gives
the means, Pearson's correlation and the relative error Σ|x − y| / Σ|y| (the mean absolute error in units of the
reference's mean magnitude; 0 for a perfect replay, 1 for one as far off as the reference is from zero).
"""

from __future__ import annotations

import math
from typing import Any

import torch
from torch import Tensor


class PairedSums:
    """The sums of paired (x, y) values added so far (module docstring)."""

    def __init__(self) -> None:
        self.sums = torch.zeros(8, dtype=torch.float64)

    def add(self, x: Tensor, y: Tensor) -> None:
        """Adds the pairs ``x``, ``y`` (same shape, any) to the sums."""
        if x.shape != y.shape:
            raise ValueError(f"PairedSums.add: x has shape {tuple(x.shape)} but y has {tuple(y.shape)}")
        x, y = x.detach().reshape(-1).to("cpu", torch.float64), y.detach().reshape(-1).to("cpu", torch.float64)
        values = [x.numel(), x.sum(), y.sum(), x.square().sum(), y.square().sum(), (x * y).sum()]
        values += [(x - y).abs().sum(), y.abs().sum()]
        self.sums += torch.tensor([float(value) for value in values], dtype=torch.float64)

    def summary(self, x_name: str, y_name: str) -> dict[str, Any]:
        """``samples``, ``<x_name>_mean``, ``<y_name>_mean``, ``correlation`` (None where either side is constant)
        and ``relative_error`` (None where the reference is all zero); means None without samples."""
        n, sx, sy, sxx, syy, sxy, abs_error, abs_y = self.sums.tolist()
        if n == 0:
            empty = {f"{x_name}_mean": None, f"{y_name}_mean": None, "correlation": None, "relative_error": None}
            return {"samples": 0, **empty}
        var_x, var_y = sxx / n - (sx / n) ** 2, syy / n - (sy / n) ** 2
        # a variance at float64 round-off of the means' squares is a constant side: no correlation to speak of
        constant = min(var_x - 1e-12 * (sx / n) ** 2, var_y - 1e-12 * (sy / n) ** 2) <= 1e-300
        correlation = None if constant else (sxy / n - sx * sy / n**2) / math.sqrt(var_x * var_y)
        return {
            "samples": int(n),
            f"{x_name}_mean": sx / n,
            f"{y_name}_mean": sy / n,
            "correlation": correlation,
            "relative_error": abs_error / abs_y if abs_y > 0 else None,
        }
