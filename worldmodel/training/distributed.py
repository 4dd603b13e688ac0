"""Data-parallel world-model training: one model, the global minibatch split across ``torchrun`` processes.

``torchrun --nproc_per_node N -m mopo.cli.main train-wm --config ...`` starts N processes with the environment
variables ``RANK``, ``WORLD_SIZE``, ``LOCAL_RANK``, ``MASTER_ADDR`` and ``MASTER_PORT``; :func:`init` joins
them into one process group (NCCL for a CUDA device, gloo for the CPU). Every process holds the same model and
draws the same global minibatch from the shared seed; :func:`shard` gives it its contiguous rows. Gradients are
summed over processes with :func:`all_reduce_gradients`, each process having scaled its loss by its share of the
rows, so all processes take the same optimizer step and stay identical (:mod:`worldmodel.training.minibatch`).

Without ``torchrun`` (or with ``WORLD_SIZE=1``) no process group exists and every function here is a no-op:
the single-process run is unchanged.
"""

from __future__ import annotations

import atexit
import os
from collections.abc import Callable, Iterable
from typing import TypeVar

import numpy as np
import torch
import torch.distributed as dist

T = TypeVar("T")


def launched() -> bool:
    """Whether this process was started by ``torchrun`` with more than one process."""
    return int(os.environ.get("WORLD_SIZE", "1")) > 1


def world_size() -> int:
    """Processes training the model (1 without a process group)."""
    return dist.get_world_size() if dist.is_initialized() else 1


def rank() -> int:
    """This process's index in ``[0, world_size())``."""
    return dist.get_rank() if dist.is_initialized() else 0


def is_main() -> bool:
    """Whether this process writes checkpoints, metrics, TensorBoard and progress (rank 0).

    Before the process group exists it reads torchrun's ``RANK``, so a command can tell before it builds the
    :class:`~worldmodel.training.trainer.Trainer`.
    """
    if dist.is_initialized():
        return dist.get_rank() == 0
    return not launched() or int(os.environ.get("RANK", "0")) == 0


def local_device(device: torch.device) -> torch.device:
    """The device of this process: a CUDA device without an index becomes ``cuda:LOCAL_RANK`` under torchrun."""
    if device.type == "cuda" and device.index is None and launched():
        return torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
    return device


def init(device: torch.device) -> None:
    """Joins the torchrun process group once (NCCL for CUDA, gloo for the CPU); a no-op without torchrun."""
    if not launched() or dist.is_initialized():
        return
    if device.type == "cuda":
        torch.cuda.set_device(device)
    dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    atexit.register(dist.destroy_process_group)


def shard(rows: np.ndarray) -> np.ndarray:
    """This process's contiguous part of ``rows`` (B,): sizes differ by at most one, in rank order."""
    return np.array_split(rows, world_size())[rank()]


def all_reduce_sum(tensor: torch.Tensor) -> torch.Tensor:
    """The sum over processes of ``tensor`` (any shape), the same on every process."""
    if world_size() > 1:
        tensor = tensor.clone()
        dist.all_reduce(tensor)
    return tensor


def all_reduce_mean(tensor: torch.Tensor, share: float) -> torch.Tensor:
    """The mean over the global batch of per-process batch means ``tensor``, each weighted by ``share`` (this
    process's rows / all rows; the shares sum to 1)."""
    return all_reduce_sum(tensor * share) if world_size() > 1 else tensor


def all_reduce_gradients(parameters: Iterable[torch.nn.Parameter]) -> None:
    """Replaces every gradient by its sum over processes (one flat all-reduce).

    Parameters without a gradient are skipped: every process runs the same graph (same rollout length, same
    heads), so the set is the same on all of them.
    """
    if world_size() == 1:
        return
    grads = [p.grad for p in parameters if p.grad is not None]
    flat = torch.cat([grad.reshape(-1) for grad in grads])
    dist.all_reduce(flat)
    for grad, summed in zip(grads, flat.split([grad.numel() for grad in grads]), strict=True):
        grad.copy_(summed.view_as(grad))


def run_on_main(compute: Callable[[], T]) -> T:
    """Runs ``compute`` on rank 0 only and returns its result on every process (the others wait for it)."""
    if world_size() == 1:
        return compute()
    result = [compute() if is_main() else None]
    dist.broadcast_object_list(result, src=0)
    return result[0]


def decorrelate_rng(seed: int, iteration: int) -> None:
    """Gives ranks other than 0 their own global torch RNG stream (dropout masks, random-head feedback).

    Called after the model is initialized (identically on every rank) and after a checkpoint restored rank 0's
    stream, so that the ranks' shards do not all draw the same masks. Rank 0 keeps the run's stream.
    """
    if rank() > 0:
        torch.manual_seed(int(np.random.SeedSequence((seed, iteration, rank())).generate_state(1, np.uint64)[0]))
