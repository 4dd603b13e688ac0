"""Timing helpers of the benchmark scripts: device synchronisation, strict fp32, best-of-N timing, the matmul peak.

The scripts run as ``python benchmarks/<script>.py``, so this module is imported from the scripts' own folder.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import torch


def sync(device: torch.device) -> None:
    """Waits for the device's queued work (CUDA kernels run asynchronously; a timer must not stop before them)."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def strict_fp32() -> str:
    """Turns TF32 off for cuBLAS and cuDNN, so every timed row and the matmul peak are computed in fp32.

    torch's cuDNN RNNs default to TF32 (``torch.backends.cudnn.rnn.fp32_precision == "tf32"`` in torch 2.13) while
    ``torch.mm`` defaults to fp32: left alone, a GRU row on a GPU would be measured against the wrong peak. Has no
    effect on the CPU. Returns the precision for the scripts' header line.
    """
    if hasattr(torch.backends.cudnn, "rnn"):  # the per-backend precision API (torch >= 2.9)
        torch.backends.cuda.matmul.fp32_precision = "ieee"
        torch.backends.cudnn.conv.fp32_precision = "ieee"
        torch.backends.cudnn.rnn.fp32_precision = "ieee"
    else:
        torch.backends.cuda.matmul.allow_tf32 = False
        torch.backends.cudnn.allow_tf32 = False
    return "fp32 (TF32 off)"


def best_time(fn: Callable[[], object], device: torch.device, steps: int, repeats: int) -> float:
    """Best seconds per call over ``repeats`` blocks of ``steps`` calls (the best block: robust to other load)."""
    best = float("inf")
    for _ in range(repeats):
        sync(device)
        start = time.perf_counter()
        for _ in range(steps):
            fn()
        sync(device)
        best = min(best, (time.perf_counter() - start) / steps)
    return best


def matmul_peak(device: torch.device, size: int, repeats: int) -> float:
    """Best fp32 FLOP/s of one ``size x size`` matrix product, after one untimed product."""
    a, b = torch.randn(size, size, device=device), torch.randn(size, size, device=device)
    a @ b
    return 2 * size**3 / best_time(lambda: a @ b, device, 1, repeats)
