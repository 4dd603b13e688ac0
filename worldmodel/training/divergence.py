"""Stopping a diverged world-model training iteration before anything of it is logged or saved.

While the iteration runs, :func:`mark_nonfinite` records per loss term the first minibatch whose weighted value
was NaN or infinite (on the device: no host synchronisation per minibatch); at its end :func:`check_finite`
raises an error that names the iteration, the terms (earliest first), the parameters and the checkpoint kept.
"""

from __future__ import annotations

import math
from pathlib import Path

import torch

from worldmodel.base.errors import NonFiniteTrainingError, name_some, nonfinite_parameters


def mark_nonfinite(first: torch.Tensor | None, weighted: torch.Tensor, index: int) -> torch.Tensor:
    """Per loss term, the first minibatch index with a non-finite weighted value, -1 where none yet (on the
    device: no host synchronisation per minibatch). Shapes: ``first`` (K,) int64 or None, ``weighted`` (K,)."""
    if first is None:
        first = torch.full(weighted.shape, -1, dtype=torch.long, device=weighted.device)
    return torch.where(~torch.isfinite(weighted) & (first < 0), index, first)


def check_finite(
    model: torch.nn.Module,
    iteration: int,
    loss_sums: dict[str, float],
    weights: dict[str, float],
    first_nonfinite: torch.Tensor,
    minibatches: int,
    checkpoint: Path,
) -> None:
    """Stops the run when a weighted loss term or a parameter of ``model`` is NaN or infinite.

    Args:
        model: The model in training.
        iteration: The iteration named in the message (the number it would be logged under).
        loss_sums: Each term's unweighted loss summed over the iteration (all processes).
        weights: Each term's loss weight (same keys as ``loss_sums``).
        first_nonfinite: Per term (same order), the first minibatch (this process) at which its weighted value
            was non-finite, -1 where never. Shape: (K,) int64.
        minibatches: Minibatches per iteration.
        checkpoint: The run's checkpoint file, named as kept or as never written.

    Raises:
        NonFiniteTrainingError: Naming the iteration, the terms (earliest first) and the parameters.
    """
    bad_terms = [name for name, value in loss_sums.items() if not math.isfinite(weights[name] * value)]
    bad_params = nonfinite_parameters(model)
    if not bad_terms and not bad_params:
        return
    first = dict(zip(loss_sums, first_nonfinite.tolist(), strict=True))
    bad_terms.sort(key=lambda name: first[name] if first[name] >= 0 else minibatches)
    described = []
    for name in bad_terms:
        text = f"world_model/loss_{name}"
        if not math.isfinite(weights[name]):
            text += f" (weight {weights[name]})"
        if first[name] >= 0:
            text += f" from minibatch {first[name] + 1} of {minibatches}"
        described.append(text)
    found = [f"non-finite {', '.join(described)}"] if described else []
    if bad_params:
        found.append(f"non-finite parameters {name_some(bad_params)}")
    kept = (
        f"the last good checkpoint {checkpoint} is kept" if checkpoint.exists() else f"{checkpoint} was never written"
    )
    raise NonFiniteTrainingError(
        f"world-model training diverged at iteration {iteration}: {'; '.join(found)}; nothing of it was "
        f"written and {kept}; lower optim.lr or check optim.weight_decay, "
        "optim.grad_clip and the loss weights, then train into a new run_dir"
    )
