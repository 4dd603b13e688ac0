"""One training minibatch: the windows drawn, their bootstrap weights, and loss terms that add up over processes.

The B window ids of a minibatch are drawn from the run's generator, identically on every process; under
data-parallel training (:mod:`worldmodel.training.distributed`) each process keeps its contiguous rows B_r of them, so
N processes see exactly the windows one process would. The loss terms a process returns are its *contribution*:
summed over processes they are the single-process loss of the whole minibatch (and so are the gradients), up to
floating-point reduction order.

- Unweighted terms are means over members and rows, so a shard's mean times its share B_r / B adds up.
- Bootstrap-weighted terms (paper, Warm-Up Strategy) are, per member e, ``sum_b w_eb l_eb / W_e`` with W_e the
  member's weight total over the *global* minibatch, then the mean over members. A shard's own weighted mean
  would divide by its own totals, which no scale factor undoes member by member. So a shard lays its members out
  as E * B_r rows of a single member with weights ``w_eb / W_e``; the weighted mean of those divides by their
  sum V, and the factor V / E gives ``sum_e sum_b w_eb l_eb / (E W_e)``, this shard's part of the global loss.

On one process none of this applies: the losses are computed exactly as before.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from worldmodel.data.windows import Batch, WindowData
from worldmodel.model.losses import StateLoss, auxiliary_losses, state_loss
from worldmodel.model.network import Prediction, WorldModel
from worldmodel.run.train_config import TrainConfig
from worldmodel.training import distributed
from worldmodel.truncation.rollout import autoregressive_rollout
from worldmodel.truncation.schedules import HorizonSchedule


@dataclass
class Minibatch:
    """This process's rows of one global minibatch.

    Attributes:
        ids: Window ids of this process's rows, shape (B_r,).
        share: B_r / B (1 on one process).
        weights: Loss weights (E, B_r): bootstrap counts, or on a shard counts / W_e (see the module); None
            without bootstrap.
        scale: Factor on every loss term of a shard (B_r / B, or V / E with bootstrap); None on one process.
    """

    ids: np.ndarray
    share: float = 1.0
    weights: torch.Tensor | None = None
    scale: torch.Tensor | float | None = None

    def global_mean(self, value: torch.Tensor) -> torch.Tensor:
        """Mean over the global minibatch of this shard's batch mean ``value`` (a scalar or a (H,) vector)."""
        return distributed.all_reduce_mean(value, self.share)

    def step_losses(
        self, prediction: Prediction, batch: Batch, target_row: int, kind: StateLoss, dims: torch.Tensor
    ) -> dict[str, torch.Tensor]:
        """Loss terms of one forecast step against row ``target_row`` of ``batch`` (this shard's contribution).

        Args:
            prediction: Members (E, B_r, D).
            batch: This shard's windows.
            target_row: Window row the prediction targets.
            kind: State loss (``nll``, ``beta_nll`` or ``mse``).
            dims: (D,) bool mask of the state dims that count.
        """
        target = batch.states[:, target_row]
        terminated = None if batch.terminated is None else batch.terminated[:, target_row]
        contacts = None if batch.contacts is None else batch.contacts[:, target_row]
        weights = self.weights
        if weights is not None and self.scale is not None:  # bootstrap on a shard: see the module docstring
            prediction, target, terminated, contacts = _members_as_rows(prediction, target, terminated, contacts)
            weights = weights.reshape(1, -1)
        terms = {"state": state_loss(prediction, target, kind, weights, dims)}
        terms.update(auxiliary_losses(prediction, terminated, contacts, weights))
        if self.scale is None:
            return terms
        return {name: value * self.scale for name, value in terms.items()}


def draw_minibatch(
    generator: torch.Generator, num_windows: int, batch_size: int, bootstrap_counts: torch.Tensor | None
) -> Minibatch:
    """Draws B = ``batch_size`` window ids (the same on every process) and keeps this process's rows.

    Args:
        generator: The run's minibatch generator (same state on every process).
        num_windows: Training windows to draw from.
        batch_size: Global minibatch size B.
        bootstrap_counts: Per-head bootstrap counts (E, num_windows), or None when no bootstrap applies.
    """
    ids = torch.randint(0, num_windows, (batch_size,), generator=generator).numpy()
    if distributed.world_size() == 1:
        weights = None if bootstrap_counts is None else bootstrap_counts[:, _on(ids, bootstrap_counts)]
        return Minibatch(ids, weights=weights)
    local = distributed.shard(ids)
    share = local.size / batch_size
    if bootstrap_counts is None:
        return Minibatch(local, share, scale=share)
    totals = bootstrap_counts[:, _on(ids, bootstrap_counts)].sum(dim=1, keepdim=True).clamp_min(1e-8)  # (E, 1)
    weights = bootstrap_counts[:, _on(local, bootstrap_counts)] / totals
    return Minibatch(local, share, weights, scale=weights.sum() / weights.shape[0])


def _on(ids: np.ndarray, like: torch.Tensor) -> torch.Tensor:
    return torch.as_tensor(ids, device=like.device)


def _members_as_rows(
    prediction: Prediction, target: torch.Tensor, terminated: torch.Tensor | None, contacts: torch.Tensor | None
) -> tuple[Prediction, torch.Tensor, torch.Tensor | None, torch.Tensor | None]:
    """(E, B_r, ...) members as one member of E * B_r rows (member-major), targets repeated to match."""
    members = prediction.num_members

    def rows(value: torch.Tensor | None) -> torch.Tensor | None:
        return None if value is None else value.reshape(1, -1, *value.shape[2:])

    def repeat(value: torch.Tensor | None) -> torch.Tensor | None:
        return None if value is None else value.expand(members, *value.shape).reshape(-1, *value.shape[1:])

    flat = Prediction(
        rows(prediction.mean),
        rows(prediction.log_std),
        rows(prediction.termination_logit),
        rows(prediction.contact_logits),
    )
    return flat, repeat(target), repeat(terminated), repeat(contacts)


def bootstrap_counts(seed: int, members: int, num_windows: int, device: torch.device | str) -> torch.Tensor:
    """Per-member bootstrap counts over the training windows, (E, num_windows) float32, drawn from ``seed``
    (paper, Warm-Up Strategy: each head sees its own resample of the windows)."""
    rng = np.random.default_rng(seed)
    counts = np.stack(
        [np.bincount(rng.integers(0, num_windows, num_windows), minlength=num_windows) for _ in range(members)]
    )
    return torch.as_tensor(counts, dtype=torch.float32, device=device)


def minibatch_loss(
    model: WorldModel,
    windows: WindowData,
    minibatch: Minibatch,
    schedule: HorizonSchedule,
    config: TrainConfig,
    informative_dims: torch.Tensor | None,
    record: bool,
) -> tuple[dict[str, torch.Tensor], int, list[float]]:
    """Loss terms (means over the executed steps), executed steps and per-step uncertainty of one minibatch: the
    autoregressive rollout of its windows, stopped where ``schedule`` says, with the losses of every step."""
    batch = windows.batch(minibatch.ids)
    terms: dict[str, list[torch.Tensor]] = {}

    def on_step(step: int, prediction: Prediction, target_row: int) -> None:
        losses = minibatch.step_losses(prediction, batch, target_row, config.loss.state, informative_dims)
        for name, value in losses.items():
            terms.setdefault(name, []).append(value)

    stats = autoregressive_rollout(
        model,
        batch.states,
        batch.actions,
        config.data.history,
        schedule.max_steps,
        schedule=schedule,
        on_step=on_step,
        record_uncertainty=record,
        reduce_batch_mean=minibatch.global_mean,
    )
    losses = {name: torch.stack(values).mean() for name, values in terms.items()}
    return losses, stats.executed_steps, stats.batch_uncertainty
