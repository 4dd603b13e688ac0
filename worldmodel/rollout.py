"""The autoregressive rollout over one batch of windows, shared by training, validation and evaluation.

A window holds ``history + forecast`` rows of one segment (worldmodel/data.py). The history
``(s_t, a_t), t < history`` is teacher-forced through the GRU in one call (:meth:`WorldModel.encode`),
which predicts ``s_history``; forecast step ``i = 1, 2, ...`` predicts ``s_{history + i - 1}`` from the
model's own previous prediction (:meth:`WorldModel.feedback_state`) and the data action. After each step a
:class:`~worldmodel.horizon` schedule decides whether to go on (paper, Sec. "Adaptive Rollout Truncation"):
when it says stop, no further step is computed, so a truncated rollout really costs less. In data-parallel
training the decision reads the uncertainty of the global minibatch, all-reduced, so every process stops alike.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import torch

from worldmodel.horizon import HorizonSchedule
from worldmodel.model import Prediction, WorldModel
from worldmodel.uncertainty import batch_uncertainty, epistemic

StepCallback = Callable[[int, Prediction, int], None]
"""Called after forecast step ``i`` (1-based) with the prediction and the target row index."""


@dataclass
class RolloutStats:
    """What one rollout executed.

    Attributes:
        executed_steps: Forecast steps actually computed (the executed rollout length).
        batch_uncertainty: Batch-mean epistemic uncertainty per executed step, length ``executed_steps``
            (only when the schedule needs it or ``record_uncertainty`` was set).
    """

    executed_steps: int = 0
    batch_uncertainty: list[float] = field(default_factory=list)


def autoregressive_rollout(
    model: WorldModel,
    states: torch.Tensor,
    actions: torch.Tensor,
    history: int,
    max_steps: int,
    schedule: HorizonSchedule | None = None,
    on_step: StepCallback | None = None,
    record_uncertainty: bool = False,
    reduce_batch_mean: Callable[[torch.Tensor], torch.Tensor] | None = None,
) -> RolloutStats:
    """Rolls the model out over a batch of windows.

    Args:
        model: The world model.
        states: Normalized states, shape (B, W, D) with ``W >= history + max_steps``.
        actions: Normalized actions, shape (B, W, A).
        history: Teacher-forced history length.
        max_steps: Forecast steps at most.
        schedule: Decides after each step whether to go on (``None``: all ``max_steps``). It gets the batch-mean
            epistemic uncertainty only at the steps it asks for (:meth:`HorizonSchedule.wants_uncertainty`):
            those are the only host syncs of a rollout on a GPU.
        on_step: Receives ``(i, prediction, target_row)`` after each executed step.
        record_uncertainty: Also return the batch-mean epistemic uncertainty of every executed step (kept on
            the device and read once at the end).
        reduce_batch_mean: Data-parallel training: turns this process's batch-mean uncertainty (a scalar, or the
            recorded steps (H,)) into the mean over the global minibatch, so every process takes the same
            truncation decision and records the same values (:meth:`~worldmodel.minibatch.Minibatch.global_mean`).

    Returns:
        The executed length and, where recorded, the uncertainty per step.
    """
    window = states.shape[1]
    if window < history + max_steps:
        raise ValueError(f"windows of {window} rows are too short for {history} history + {max_steps} forecast steps")
    stats = RolloutStats()
    recorded: list[torch.Tensor] = []
    prediction, hidden = model.encode(states[:, :history], actions[:, :history])
    for step in range(1, max_steps + 1):
        target_row = history + step - 1
        if on_step is not None:
            on_step(step, prediction, target_row)
        stats.executed_steps = step
        wanted = schedule is not None and schedule.wants_uncertainty(step)
        uncertainty = None
        if wanted or record_uncertainty:
            uncertainty = batch_uncertainty(epistemic(prediction, model.uncertainty_dims)).detach()
        if record_uncertainty:
            recorded.append(uncertainty)
        if wanted and reduce_batch_mean is not None:
            uncertainty = reduce_batch_mean(uncertainty)
        if step == max_steps or (
            schedule is not None and schedule.should_stop(step, float(uncertainty) if wanted else None)
        ):
            break
        next_input = model.feedback_state(prediction)
        prediction, hidden = model.step(hidden, next_input, actions[:, target_row])
    if recorded:
        steps = torch.stack(recorded)
        stats.batch_uncertainty = (steps if reduce_batch_mean is None else reduce_batch_mean(steps)).tolist()
    return stats
