"""Timing helpers of the benchmark scripts: device synchronisation, the fp32 precision (TF32 off or on), best-of-N
timing, the matmul peak.

The scripts run as ``python benchmarks/<script>.py``, so this module is imported from the scripts' own folder.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import torch


def sync(device: torch.device) -> None:
    """Waits for the device's queued work (CUDA kernels run asynchronously; a timer must not stop before them)."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)


PRECISIONS = {"fp32": "fp32 (TF32 off)", "tf32": "TF32 on"}
"""The fp32 precisions a script can time, by the name of ``--precisions``, with their header text."""


def add_precisions(parser: argparse.ArgumentParser) -> None:
    """The ``--precisions`` argument of a script: one block of rows per precision, each with its own matmul peak."""
    parser.add_argument(
        "--precisions",
        nargs="+",
        choices=list(PRECISIONS),
        default=["fp32"],
        help="fp32 (TF32 off) and/or tf32 (TF32 matmuls, convolutions and RNNs); one block of rows each",
    )


def set_precision(precision: str = "fp32") -> str:
    """Sets the fp32 precision of cuBLAS and cuDNN: full fp32 (``fp32``, the default of every script) or TF32
    (``tf32``) for matmuls, convolutions and RNNs alike; returns the precision's header text.

    torch's cuDNN RNNs default to TF32 (``torch.backends.cudnn.rnn.fp32_precision == "tf32"`` in torch 2.13) while
    ``torch.mm`` defaults to fp32: left alone, a GRU row on a GPU would be measured against the wrong peak, so both
    are set, and the matmul peak is measured in the same precision. The switches are the ``allow_tf32`` ones, which
    torch keeps in step with the per-operator ``fp32_precision`` values; setting only the latter to ``ieee`` leaves
    ``cudnn.allow_tf32`` on, and torch 2.13 refuses that mix where it reads the flags back (``torch.onnx.export`` of
    a trained policy). Has no effect on the CPU.
    """
    tf32 = precision == "tf32"
    torch.backends.cuda.matmul.allow_tf32 = tf32
    torch.backends.cudnn.allow_tf32 = tf32
    return PRECISIONS[precision]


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
