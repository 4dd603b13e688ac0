"""The autoregressive rollout over one batch of windows, shared by training, validation and evaluation.

A window holds ``history + forecast`` rows (CONTRACTS: data conventions). The history
``(s_t, a_t), t < history`` is teacher-forced through the GRU in one call (:meth:`WorldModel.encode`),
which predicts ``s_history``; forecast step ``i = 1, 2, ...`` predicts ``s_{history + i - 1}`` from the
model's own previous prediction (:meth:`WorldModel.feedback_state`) and the data action. After each step a
:class:`~worldmodel.horizon` schedule decides whether to go on (paper, Sec. "Adaptive Rollout Truncation"):
when it says stop, no further step is computed, so a truncated rollout really costs less.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import torch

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
    should_stop: Callable[[int, float | None], bool] | None = None,
    on_step: StepCallback | None = None,
    record_uncertainty: bool = False,
) -> RolloutStats:
    """Rolls the model out over a batch of windows.

    Args:
        model: The world model.
        states: Normalized states, shape (B, W, D) with ``W >= history + max_steps``.
        actions: Normalized actions, shape (B, W, A).
        history: Teacher-forced history length.
        max_steps: Forecast steps at most.
        should_stop: ``should_stop(i, u_i)`` after step ``i``; ``u_i`` is the batch-mean epistemic
            uncertainty of step ``i`` when ``record_uncertainty`` is set, else ``None``.
        on_step: Receives ``(i, prediction, target_row)`` after each executed step.
        record_uncertainty: Compute the batch-mean epistemic uncertainty at each step (one host sync
            per step on a GPU; fixed schedules leave it off).

    Returns:
        The executed length and, where computed, the uncertainty per step.
    """
    window = states.shape[1]
    if window < history + max_steps:
        raise ValueError(f"windows of {window} rows are too short for {history} history + {max_steps} forecast steps")
    stats = RolloutStats()
    prediction, hidden = model.encode(states[:, :history], actions[:, :history])
    for step in range(1, max_steps + 1):
        target_row = history + step - 1
        if on_step is not None:
            on_step(step, prediction, target_row)
        stats.executed_steps = step
        uncertainty = None
        if record_uncertainty:
            uncertainty = float(batch_uncertainty(epistemic(prediction)).detach())
            stats.batch_uncertainty.append(uncertainty)
        if step == max_steps or (should_stop is not None and should_stop(step, uncertainty)):
            break
        next_input = model.feedback_state(prediction)
        prediction, hidden = model.step(hidden, next_input, actions[:, target_row])
    return stats
