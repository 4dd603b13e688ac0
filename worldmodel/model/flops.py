"""Analytic FLOP counts of the world model (paper, Appendix Compute savings: FLOPs measured GRU-inclusive).

Convention: a multiply-accumulate is 2 FLOPs and only matrix products are counted, exactly what
``torch.utils.flop_counter.FlopCounterMode`` counts (``mm``/``addmm``/``bmm``/``baddbmm``; bias adds,
gates and activations are not counted; they add ~17 H FLOPs per GRU layer and step, < 1 % at H = 256).
Training FLOPs = 3 x forward (backward costs two matmuls per forward matmul: input and weight gradients).

Per batch element, with I = D + A input, H hidden, L layers:

- one GRU step: ``2 * 3 * (I * H + H * H) + (L - 1) * 2 * 3 * (H * H + H * H)``, times E for independent
  backbones;
- one head evaluation: ``E * 2 * sum(in_l * out_l)`` over the MLP layers; for MC-Dropout the first layer is
  computed once and the others K times;
- a window of ``history`` + ``horizon`` forecast steps: ``history + horizon - 1`` GRU steps (forecast step 1
  is predicted from the history's last GRU output) and ``horizon`` head evaluations.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

from worldmodel.model.network import WorldModel

TRAINING_FLOPS_FACTOR = 3
"""Forward + backward = 3 x forward (the usual 2N + 4N convention of 6N per parameter and token)."""


def gru_step_flops(input_size: int, hidden_size: int, num_layers: int) -> int:
    """Matmul FLOPs of one step of a multi-layer GRU for one batch element."""
    first = 2 * 3 * (input_size * hidden_size + hidden_size * hidden_size)
    return first + (num_layers - 1) * 2 * 3 * (2 * hidden_size * hidden_size)


@dataclass(frozen=True)
class ModelFlops:
    """Forward matmul FLOPs per batch element of one model.

    Attributes:
        gru_step: One recurrent step (all members).
        heads: One evaluation of all prediction heads (all members / passes).
    """

    gru_step: int
    heads: int
    forecast_streams: int = 1
    """GRU passes per autoregressive step: E with ``per_head`` feedback on a shared backbone, else 1."""

    @classmethod
    def of(cls, model: WorldModel) -> ModelFlops:
        c = model.config
        gru = gru_step_flops(model.state_dim + model.action_dim, c.hidden_size, c.num_layers)
        if c.backbone == "independent":
            gru *= model.num_members
        sizes = [c.hidden_size, *model.head_widths, model.output_size]
        layers = [2 * a * b for a, b in itertools.pairwise(sizes)]
        if c.kind == "ensemble":
            heads = model.num_members * sum(layers)
        else:
            heads = layers[0] + model.num_members * sum(layers[1:])
        streams = model.num_members if c.backbone == "shared" and c.feedback == "per_head" else 1
        return cls(gru, heads, streams)

    def encode(self, steps: int) -> int:
        """``encode`` of a ``steps``-long history (GRU over all steps, heads once)."""
        return steps * self.gru_step + self.heads

    def step(self) -> int:
        """One autoregressive ``step`` fed back from a prediction (all streams)."""
        return self.forecast_streams * self.gru_step + self.heads

    def window_forward(self, history: int, horizon: int) -> int:
        """A training window: ``encode(history)`` gives forecast step 1, then ``horizon - 1`` steps."""
        return self.encode(history) + (horizon - 1) * self.step()

    def window_training(self, history: int, horizon: int) -> int:
        """Forward + backward of one window (:data:`TRAINING_FLOPS_FACTOR` x forward)."""
        return TRAINING_FLOPS_FACTOR * self.window_forward(history, horizon)


def training_flops(model: WorldModel, batch_size: int, history: int, horizon: int) -> float:
    """Training FLOPs (forward + backward) of one minibatch of ``batch_size`` windows with ``horizon`` executed
    forecast steps after a ``history``-step teacher-forced history."""
    return float(batch_size * ModelFlops.of(model).window_training(history, horizon))
