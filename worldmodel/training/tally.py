"""What the minibatches of one world-model training iteration add up to.

The loss sums stay on the device and are read once per iteration (after the sum over processes), so the
minibatch loop never waits for the host.
"""

from __future__ import annotations

import numpy as np
import torch

from worldmodel.training.divergence import mark_nonfinite


class IterationTally:
    """Running sums over the minibatches of one iteration. F = forecast steps, K = loss terms.

    Attributes:
        executed: Executed forecast steps of each minibatch so far.
        loss_sums: Each term's unweighted loss summed over the minibatches, on the device.
        step_uncertainty: Batch-mean epistemic uncertainty summed per forecast step. Shape: (F,).
        step_counts: Minibatches that recorded an uncertainty at each forecast step. Shape: (F,).
        flops: Training FLOPs of the minibatches (:func:`~worldmodel.model.flops.training_flops`).
        first_nonfinite: Per term, the first minibatch whose weighted value was non-finite, -1 where none
            (:func:`~worldmodel.training.divergence.mark_nonfinite`); None before the first minibatch. Shape: (K,)
            int64.
    """

    def __init__(self, forecast: int) -> None:
        self.executed: list[int] = []
        self.loss_sums: dict[str, torch.Tensor] = {}
        self.step_uncertainty = np.zeros(forecast)
        self.step_counts = np.zeros(forecast)
        self.flops = 0.0
        self.first_nonfinite: torch.Tensor | None = None

    def add(
        self,
        losses: dict[str, torch.Tensor],
        weighted: torch.Tensor,
        steps: int,
        uncertainty: list[float],
        flops: float,
    ) -> None:
        """Adds one minibatch.

        Args:
            losses: Its unweighted loss terms (scalars), in the same order on every minibatch.
            weighted: The same terms times their weights, detached. Shape: (K,).
            steps: Forecast steps it executed.
            uncertainty: Its batch-mean epistemic uncertainty per executed step (empty when not recorded).
            flops: Its training FLOPs.
        """
        self.first_nonfinite = mark_nonfinite(self.first_nonfinite, weighted, len(self.executed))
        self.executed.append(steps)
        for name, value in losses.items():
            self.loss_sums[name] = self.loss_sums.get(name, 0.0) + value.detach()  # summed on the device, read once
        self.step_uncertainty[: len(uncertainty)] += uncertainty
        self.step_counts[: len(uncertainty)] += 1
        self.flops += flops

    @property
    def rollout_length(self) -> float:
        """Executed rollout length of the iteration: the mean over its minibatches."""
        return float(np.mean(self.executed))

    def mean_uncertainty(self) -> np.ndarray:
        """Mean uncertainty per forecast step over the minibatches that reached it, NaN where none. Shape: (F,)."""
        return np.divide(
            self.step_uncertainty,
            self.step_counts,
            out=np.full_like(self.step_uncertainty, np.nan),
            where=self.step_counts > 0,
        )
