"""Recurrent ensemble world model: GRU backbone + E batched prediction heads (paper, Method: World Model Architecture).

The model works in *normalized* (z-scored) state and action space. One forward step reads ``(s_t, a_t)`` and
predicts ``s_{t+1}`` as a Gaussian per member: ``mean = s_t + delta`` (residual on the last input state) and a
softly bounded ``log_std``. Members are either

- ``kind="ensemble"``: E MLP heads on one GRU (``backbone="shared"``, the paper's model) or on E independent
  GRUs (``backbone="independent"``, still one batched computation, each member feeding back its own prediction);
- ``kind="mc_dropout"``: one wider MLP head whose dropout stays active at inference; K stochastic passes are one
  batched computation (the batch is expanded K times, masks independent per pass), so every
  :class:`Prediction` has the same ``(E, B, D)`` layout with E = K and the uncertainty code is shared.

Auxiliary outputs (termination logit, C contact logits) are extra output units of the *same* per-member last
layer, so they cost one wider matmul and share each member's features.

The recurrent hidden state is explicit: it is passed in and returned, never stored in the module, so one
model serves training windows and thousands of imagined environments alike.
"""

from __future__ import annotations

import dataclasses
import itertools
from dataclasses import dataclass
from typing import Literal, get_args, get_type_hints

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from worldmodel.ensemble import BatchedGRU, EnsembleLinear
from worldmodel.errors import ConfigError
from worldmodel.ranges import bounded, check_ranges

Kind = Literal["ensemble", "mc_dropout"]
Backbone = Literal["shared", "independent"]
Activation = Literal["elu", "relu", "silu"]
Feedback = Literal["mean", "random_head", "per_head"]
UncertaintyDims = Literal["all", "informative"]

_ACTIVATIONS = {"elu": F.elu, "relu": F.relu, "silu": F.silu}


@dataclass
class ModelConfig:
    """Architecture of the world model (paper, Method: World Model Architecture)."""

    kind: Kind = "ensemble"
    """``ensemble``: E prediction heads; ``mc_dropout``: one wider head with dropout active at inference."""
    backbone: Backbone = "shared"
    """``shared``: one GRU under all heads (paper); ``independent``: one GRU per member (ensemble only)."""
    hidden_size: int = bounded(256, low=1)
    """GRU hidden units per layer (H)."""
    num_layers: int = bounded(2, low=1)
    """Stacked GRU layers."""
    num_heads: int = bounded(5, low=1)
    """Ensemble members E (``kind="ensemble"``)."""
    head_hidden: list[int] = bounded([256, 256], low=1)
    """Hidden widths of each member's MLP head (before the MC-Dropout width factor)."""
    activation: Activation = "elu"
    """Activation of the MLP heads."""
    dropout: float = bounded(0.1, 0, 1, open_high=True)
    """MC-Dropout probability p after every hidden layer of the head (paper: 0.1, 0.4, 0.8)."""
    dropout_passes: int = bounded(10, low=1)
    """MC-Dropout stochastic passes K, computed as one batch; ``num_members`` = K."""
    dropout_width_factor: float | None = bounded(None, low=0, open_low=True, none=True)
    """MC-Dropout head widths = round(factor * head_hidden). ``None``: the factor is solved so that the single
    head's parameter count matches ``num_heads`` ensemble heads (capacity match, paper Method); with the
    default sizes this gives widths 758 for 256 (factor ~2.96; hidden-hidden weights grow as factor^2)."""
    min_log_std: float = bounded(-10.0)
    """Soft lower bound of the predicted log-std (normalized units)."""
    max_log_std: float = bounded(2.0)
    """Soft upper bound of the predicted log-std: ``y = min + softplus(x - min)``, then ``max - softplus(max - y)``
    as in PETS/MBPO, so gradients never vanish at a bound. The result is below ``max`` and above
    ``min - exp(-(max - min))`` (the lower bound is exact up to 6e-6 with the defaults)."""
    feedback: Feedback = "mean"
    """State fed back autoregressively: ``mean`` of the member means, the mean of one ``random_head`` per batch
    element, or ``per_head``: every head feeds back its own mean through the shared GRU (E streams after the
    shared history, the GRU runs on E x B inputs per forecast step, as RWM-U's training loss does), so the members'
    trajectories separate and their disagreement compounds with the horizon. Ignored for
    ``backbone="independent"``, where every member feeds back its own mean anyway."""
    uncertainty_dims: UncertaintyDims = "all"
    """State dims every u of this model averages over (truncation, calibration, validation, imagination): ``all``
    D (the paper's mean over D), or ``informative``, the dims the loss uses: all but those held constant
    (:attr:`WorldModel.fixed_dims`, ``data.constant_dims: passthrough``; Ant-v5's 24 always-zero contact forces).
    The members agree exactly on a held dim, so ``all`` is ``informative`` times (informative dims) / D: the same
    truncation decisions against a threshold calibrated the same way, on another scale. Thresholds are kept per
    setting (:func:`worldmodel.thresholds.estimator_key`)."""

    def __post_init__(self) -> None:
        hints = get_type_hints(type(self))
        for f in dataclasses.fields(self):
            if getattr(hints[f.name], "__origin__", None) is Literal and getattr(self, f.name) not in get_args(
                hints[f.name]
            ):
                raise ConfigError(
                    f"ModelConfig.{f.name}: expected one of {get_args(hints[f.name])}, got {getattr(self, f.name)!r}"
                )
        check_ranges(self, "model")
        checks = [
            (self.min_log_std < self.max_log_std, "min_log_std must be below max_log_std"),
            (
                not (self.kind == "mc_dropout" and self.backbone == "independent"),
                "kind=mc_dropout needs backbone=shared (the dropout passes share one GRU)",
            ),
            (
                not (self.kind == "mc_dropout" and self.feedback == "per_head"),
                "feedback=per_head needs kind=ensemble (dropout passes are not persistent members)",
            ),
        ]
        for ok, message in checks:
            if not ok:
                raise ConfigError(f"ModelConfig: {message}; fix the model section of the config")


@dataclass
class Prediction:
    """One predicted step for every member. E = heads (ensemble) or dropout passes K (MC-Dropout).

    Attributes:
        mean: Normalized next state, residual already added. Shape: (E, B, D).
        log_std: Softly bounded log standard deviation. Shape: (E, B, D).
        termination_logit: Termination logit, or None without a termination head. Shape: (E, B).
        contact_logits: Contact logits, or None without contacts. Shape: (E, B, C).
    """

    mean: Tensor
    log_std: Tensor
    termination_logit: Tensor | None = None
    contact_logits: Tensor | None = None

    @property
    def num_members(self) -> int:
        return self.mean.shape[0]


def mc_dropout_width_factor(config: ModelConfig, input_size: int, output_size: int) -> float:
    """Width factor f so that one MLP with widths round(f * head_hidden) has ~E ensemble heads' parameters."""
    if config.dropout_width_factor is not None:
        return config.dropout_width_factor
    target = config.num_heads * _mlp_parameters([input_size, *config.head_hidden, output_size])
    low, high = 1.0, float(config.num_heads)
    for _ in range(60):  # parameter count is monotonic in f; bisection
        mid = 0.5 * (low + high)
        widths = [max(1, round(mid * w)) for w in config.head_hidden]
        low, high = (mid, high) if _mlp_parameters([input_size, *widths, output_size]) < target else (low, mid)
    return 0.5 * (low + high)


def _mlp_parameters(sizes: list[int]) -> int:
    return sum((a + 1) * b for a, b in itertools.pairwise(sizes))


def gru_step(gru: nn.GRU, x: Tensor, hidden: Tensor) -> Tensor:
    """One time step of a multi-layer ``nn.GRU`` (its parameters, its gate equations) written out as ops.

    The same numbers as ``gru(x.unsqueeze(1), hidden)`` to float rounding, but as plain matmuls and elementwise
    ops, which ``torch.compile`` fuses (``nn.GRU`` is one opaque kernel to it) and which skip ``nn.GRU``'s
    per-call sequence handling. x (B, I), hidden (layers, B, H) -> the new hidden (layers, B, H); the top
    layer is the output.
    """
    layer_input, states = x, []
    for layer in range(gru.num_layers):
        previous = hidden[layer]
        input_gates = torch.addmm(
            getattr(gru, f"bias_ih_l{layer}"), layer_input, getattr(gru, f"weight_ih_l{layer}").t()
        )
        hidden_gates = torch.addmm(getattr(gru, f"bias_hh_l{layer}"), previous, getattr(gru, f"weight_hh_l{layer}").t())
        i_r, i_z, i_n = input_gates.chunk(3, dim=-1)
        h_r, h_z, h_n = hidden_gates.chunk(3, dim=-1)
        reset = torch.sigmoid(i_r + h_r)
        update = torch.sigmoid(i_z + h_z)
        candidate = torch.tanh(i_n + reset * h_n)
        layer_input = candidate + update * (previous - candidate)
        states.append(layer_input)
    return torch.stack(states)


class WorldModel(nn.Module):
    """GRU world model with E Gaussian prediction heads (paper, Method; RWM-U of Li et al. 2025).

    Args:
        config: Architecture.
        state_dim: D.
        action_dim: A.
        contact_dim: C, number of contact logits (0: no contact head).
        has_termination: Whether to predict a termination logit.
    """

    def __init__(
        self, config: ModelConfig, state_dim: int, action_dim: int, contact_dim: int = 0, has_termination: bool = False
    ) -> None:
        super().__init__()
        if state_dim < 1 or action_dim < 1 or contact_dim < 0:
            raise ValueError(
                f"WorldModel: state_dim and action_dim must be >= 1 and contact_dim >= 0, got "
                f"{state_dim}, {action_dim}, {contact_dim}; take them from the dataset metadata"
            )
        self.config = config
        self.state_dim, self.action_dim = state_dim, action_dim
        self.contact_dim, self.has_termination = contact_dim, has_termination
        self.output_size = 2 * state_dim + int(has_termination) + contact_dim
        self._activation = _ACTIVATIONS[config.activation]
        input_size = state_dim + action_dim
        if config.kind == "ensemble":
            self.num_members = config.num_heads
            widths = list(config.head_hidden)
        else:
            self.num_members = config.dropout_passes
            factor = mc_dropout_width_factor(config, config.hidden_size, self.output_size)
            widths = [max(1, round(factor * w)) for w in config.head_hidden]
        self.head_widths = widths
        if config.backbone == "shared":
            self.gru: nn.Module = nn.GRU(input_size, config.hidden_size, config.num_layers, batch_first=True)
        else:
            self.gru = BatchedGRU(self.num_members, input_size, config.hidden_size, config.num_layers)
        sizes = [config.hidden_size, *widths, self.output_size]
        if config.kind == "ensemble":
            self.head = nn.ModuleList(EnsembleLinear(self.num_members, a, b) for a, b in itertools.pairwise(sizes))
        else:
            self.head = nn.ModuleList(nn.Linear(a, b) for a, b in itertools.pairwise(sizes))
        # (D,) bool: state dims held constant (zero std in the training data, data.constant_dims=passthrough):
        # predicted as the last state with the smallest std and left out of the losses. A buffer, so
        # checkpoints carry it; set with fix_dims().
        self.register_buffer("fixed_dims", torch.zeros(state_dim, dtype=torch.bool))

    def fix_dims(self, dims: list[int]) -> None:
        """Holds the given state dims constant (see :attr:`fixed_dims`)."""
        self.fixed_dims.zero_()
        if dims:
            self.fixed_dims[torch.as_tensor(dims, dtype=torch.long)] = True

    @property
    def uncertainty_dims(self) -> Tensor | None:
        """(D,) bool mask of the state dims u averages over (``ModelConfig.uncertainty_dims``): the informative dims
        (not :attr:`fixed_dims`, the dims the loss uses), or None for all D. Every consumer of u passes it."""
        return ~self.fixed_dims if self.config.uncertainty_dims == "informative" else None

    def initial_hidden(self, batch: int, device: torch.device | str | None = None) -> Tensor:
        """Zero hidden state: (layers, B, H) for a shared backbone, (E, layers, B, H) for independent ones."""
        shape = (self.config.num_layers, batch, self.config.hidden_size)
        if self.config.backbone == "independent":
            shape = (self.num_members, *shape)
        return torch.zeros(shape, device=device if device is not None else self.head[0].weight.device)

    def encode(self, states: Tensor, actions: Tensor, hidden: Tensor | None = None) -> tuple[Prediction, Tensor]:
        """Runs a teacher-forced history through the GRU in one fused call and predicts the next state.

        Args:
            states: Normalized states s_0..s_{T-1}. Shape: (B, T, D).
            actions: Normalized actions a_0..a_{T-1}. Shape: (B, T, A).
            hidden: Hidden state before s_0, or None for zeros (see :meth:`initial_hidden`).

        Returns:
            The prediction of s_T (members (E, B, D)) and the hidden state after the history.
        """
        if (
            states.dim() != 3
            or states.shape[-1] != self.state_dim
            or actions.shape != (*states.shape[:2], self.action_dim)
        ):
            raise ValueError(
                f"encode: expected states (B, T, {self.state_dim}) and actions (B, T, {self.action_dim}), "
                f"got {tuple(states.shape)} and {tuple(actions.shape)}"
            )
        if hidden is None:
            hidden = self.initial_hidden(states.shape[0], states.device)
        x = torch.cat([states, actions], dim=-1)
        if self.config.backbone == "shared":
            outputs, hidden = self.gru(x, hidden)
            features = outputs[:, -1]
        else:
            outputs, hidden = self.gru(x, hidden)
            features = outputs[:, :, -1]
        return self._predict(features, states[:, -1]), hidden

    def step(self, hidden: Tensor, state: Tensor, action: Tensor) -> tuple[Prediction, Tensor]:
        """One autoregressive step.

        Args:
            hidden: (layers, B, H) shared ((layers, E x B, H) once ``per_head`` streams split), or
                (E, layers, B, H) independent.
            state: Normalized current state (B, D); with an independent backbone or ``per_head`` feedback also per
                member (E, B, D).
            action: Normalized action (B, A).

        Returns:
            The prediction of the next state and the new hidden state (same shape as ``hidden``).
        """
        per_member = state.dim() == 3
        streams = self.config.backbone == "independent" or self.config.feedback == "per_head"
        if (
            state.shape[-1] != self.state_dim
            or action.shape != (state.shape[-2], self.action_dim)
            or (per_member and (not streams or state.shape[0] != self.num_members))
        ):
            raise ValueError(
                f"step: expected state (B, {self.state_dim}) (or (E={self.num_members}, B, {self.state_dim}) with an "
                f"independent backbone or per_head feedback) and action (B, {self.action_dim}); got "
                f"{tuple(state.shape)} and {tuple(action.shape)} with backbone={self.config.backbone}"
            )
        if self.config.backbone == "shared" and per_member:
            # per_head: E streams through the shared GRU, batched as E x B; the hidden state of the shared
            # history (layers, B, H) is copied to every stream on the first forecast step.
            members, batch = state.shape[:2]
            if hidden.shape[1] == batch:
                hidden = hidden.unsqueeze(1).expand(-1, members, -1, -1).reshape(hidden.shape[0], -1, hidden.shape[-1])
            x = torch.cat([state, action.expand(members, *action.shape)], dim=-1).reshape(members * batch, -1)
            hidden = gru_step(self.gru, x, hidden)
            features = hidden[-1].reshape(members, batch, -1)
        elif self.config.backbone == "shared":
            hidden = gru_step(self.gru, torch.cat([state, action], dim=-1), hidden)
            features = hidden[-1]
        else:
            if per_member:
                action = action.expand(self.num_members, *action.shape)
            outputs, hidden = self.gru(torch.cat([state, action], dim=-1).unsqueeze(-2), hidden)
            features = outputs[:, :, 0]
        return self._predict(features, state), hidden

    def feedback_state(self, prediction: Prediction) -> Tensor:
        """The state fed into the next :meth:`step` (per ``config.feedback``).

        Returns:
            (B, D) for a shared backbone: the mean over members, or one random member per batch element (global
            torch RNG). (E, B, D) for independent backbones and ``per_head`` feedback: each member's own mean.
        """
        if self.config.backbone == "independent" or self.config.feedback == "per_head":
            return prediction.mean
        if self.config.feedback == "mean":
            return prediction.mean.mean(dim=0)
        members, batch = prediction.mean.shape[:2]
        pick = torch.randint(members, (batch,), device=prediction.mean.device)
        return prediction.mean[pick, torch.arange(batch, device=pick.device)]

    def _predict(self, features: Tensor, last_state: Tensor) -> Prediction:
        """features (B, H) shared or (E, B, H); last_state (B, D) or (E, B, D) -> Prediction (E, B, D)."""
        x = features
        if self.config.kind == "ensemble":
            for layer in self.head[:-1]:
                x = self._activation(layer(x))
            out = self.head[-1](x)
        else:  # first layer is deterministic: computed once, then K independent dropout masks
            first = self._activation(self.head[0](features))
            x = F.dropout(first.expand(self.num_members, *first.shape), self.config.dropout, training=True)
            for layer in self.head[1:-1]:
                x = F.dropout(self._activation(layer(x)), self.config.dropout, training=True)
            out = self.head[-1](x)
        d = self.state_dim
        mean = last_state + out[..., :d].masked_fill(self.fixed_dims, 0.0)
        low, high = self.config.min_log_std, self.config.max_log_std
        log_std = low + F.softplus(out[..., d : 2 * d] - low)
        log_std = (high - F.softplus(high - log_std)).masked_fill(self.fixed_dims, low)
        termination = out[..., 2 * d] if self.has_termination else None
        start = 2 * d + int(self.has_termination)
        contacts = out[..., start:] if self.contact_dim else None
        return Prediction(mean, log_std, termination, contacts)
