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
import math
from dataclasses import dataclass, field
from typing import Literal, get_args, get_type_hints

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from worldmodel.config import ConfigError

Kind = Literal["ensemble", "mc_dropout"]
Backbone = Literal["shared", "independent"]
Activation = Literal["elu", "relu", "silu"]
Feedback = Literal["mean", "random_head", "per_head"]
StateLoss = Literal["nll", "beta_nll", "mse"]

_LOG_2PI = math.log(2.0 * math.pi)
_ACTIVATIONS = {"elu": F.elu, "relu": F.relu, "silu": F.silu}


@dataclass
class ModelConfig:
    """Architecture of the world model (paper, Method: World Model Architecture)."""

    kind: Kind = "ensemble"
    """``ensemble``: E prediction heads; ``mc_dropout``: one wider head with dropout active at inference."""
    backbone: Backbone = "shared"
    """``shared``: one GRU under all heads (paper); ``independent``: one GRU per member (ensemble only)."""
    hidden_size: int = 256
    """GRU hidden units per layer (H)."""
    num_layers: int = 2
    """Stacked GRU layers."""
    num_heads: int = 5
    """Ensemble members E (``kind="ensemble"``)."""
    head_hidden: list[int] = field(default_factory=lambda: [256, 256])
    """Hidden widths of each member's MLP head (before the MC-Dropout width factor)."""
    activation: Activation = "elu"
    """Activation of the MLP heads."""
    dropout: float = 0.1
    """MC-Dropout probability p after every hidden layer of the head (paper: 0.1, 0.4, 0.8)."""
    dropout_passes: int = 10
    """MC-Dropout stochastic passes K, computed as one batch; ``num_members`` = K."""
    dropout_width_factor: float | None = None
    """MC-Dropout head widths = round(factor * head_hidden). ``None``: the factor is solved so that the single
    head's parameter count matches ``num_heads`` ensemble heads (capacity match, paper Method); with the
    default sizes this gives widths 758 for 256 (factor ~2.96; hidden-hidden weights grow as factor^2)."""
    min_log_std: float = -10.0
    """Soft lower bound of the predicted log-std (normalized units)."""
    max_log_std: float = 2.0
    """Soft upper bound of the predicted log-std: ``y = min + softplus(x - min)``, then ``max - softplus(max - y)``
    as in PETS/MBPO, so gradients never vanish at a bound. The result is below ``max`` and above
    ``min - exp(-(max - min))`` (the lower bound is exact up to 6e-6 with the defaults)."""
    feedback: Feedback = "mean"
    """State fed back autoregressively: ``mean`` of the member means, the mean of one ``random_head`` per batch
    element, or ``per_head``: every head feeds back its own mean through the shared GRU (E streams after the
    shared history, the GRU runs on E x B inputs per forecast step, as RWM-U's rollout does), so the members'
    trajectories separate and their disagreement compounds with the horizon. Ignored for
    ``backbone="independent"``, where every member feeds back its own mean anyway."""

    def __post_init__(self) -> None:
        hints = get_type_hints(type(self))
        for f in dataclasses.fields(self):
            if getattr(hints[f.name], "__origin__", None) is Literal and getattr(self, f.name) not in get_args(
                hints[f.name]
            ):
                raise ConfigError(
                    f"ModelConfig.{f.name}: expected one of {get_args(hints[f.name])}, got {getattr(self, f.name)!r}"
                )
        checks = [
            (self.hidden_size >= 1 and self.num_layers >= 1, "hidden_size and num_layers must be >= 1"),
            (self.num_heads >= 1, "num_heads must be >= 1"),
            (all(w >= 1 for w in self.head_hidden), f"head_hidden widths must be >= 1, got {self.head_hidden}"),
            (0.0 <= self.dropout < 1.0, f"dropout must be in [0, 1), got {self.dropout}"),
            (self.dropout_passes >= 1, "dropout_passes must be >= 1"),
            (self.dropout_width_factor is None or self.dropout_width_factor > 0, "dropout_width_factor must be > 0"),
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


def ensemble_linear(x: Tensor, weight: Tensor, bias: Tensor) -> Tensor:
    """Applies E affine maps at once.

    Args:
        x: Per-member input (E, N, I), or one input shared by all members (N, I) (a single mm).
        weight: (E, I, O).
        bias: (E, 1, O).

    Returns:
        (E, N, O).
    """
    if x.dim() == 2:
        members, inputs, outputs = weight.shape
        flat = x @ weight.transpose(0, 1).reshape(inputs, members * outputs)
        return flat.view(-1, members, outputs).transpose(0, 1) + bias
    return torch.baddbmm(bias, x, weight)


def _init_uniform(tensor: Tensor, fan_in: int) -> None:
    bound = 1.0 / math.sqrt(fan_in)
    nn.init.uniform_(tensor, -bound, bound)


class EnsembleLinear(nn.Module):
    """E independent linear layers computed by one ``baddbmm`` (or one ``mm`` for a shared input)."""

    def __init__(self, members: int, in_features: int, out_features: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.empty(members, in_features, out_features))
        self.bias = nn.Parameter(torch.empty(members, 1, out_features))
        _init_uniform(self.weight, in_features)  # nn.Linear's default scale, drawn independently per member
        _init_uniform(self.bias, in_features)

    def forward(self, x: Tensor) -> Tensor:
        """(E, N, I) or shared (N, I) -> (E, N, O)."""
        return ensemble_linear(x, self.weight, self.bias)


class BatchedGRU(nn.Module):
    """E independent multi-layer GRUs (PyTorch gate equations) as batched matmuls; hidden (E, layers, B, H)."""

    def __init__(self, members: int, input_size: int, hidden_size: int, num_layers: int) -> None:
        super().__init__()
        self.hidden_size = hidden_size
        self.input_weights = nn.ParameterList()
        self.input_biases = nn.ParameterList()
        self.hidden_weights = nn.ParameterList()
        self.hidden_biases = nn.ParameterList()
        for layer in range(num_layers):
            size_in = input_size if layer == 0 else hidden_size
            for params, shape in (
                (self.input_weights, (members, size_in, 3 * hidden_size)),
                (self.input_biases, (members, 1, 3 * hidden_size)),
                (self.hidden_weights, (members, hidden_size, 3 * hidden_size)),
                (self.hidden_biases, (members, 1, 3 * hidden_size)),
            ):
                tensor = nn.Parameter(torch.empty(shape))
                _init_uniform(tensor, hidden_size)  # nn.GRU's default init
                params.append(tensor)

    def _cell(self, layer: int, input_gates: Tensor, hidden: Tensor) -> Tensor:
        hidden_gates = torch.baddbmm(self.hidden_biases[layer], hidden, self.hidden_weights[layer])
        i_r, i_z, i_n = input_gates.chunk(3, dim=-1)
        h_r, h_z, h_n = hidden_gates.chunk(3, dim=-1)
        reset = torch.sigmoid(i_r + h_r)
        update = torch.sigmoid(i_z + h_z)
        candidate = torch.tanh(i_n + reset * h_n)
        return candidate + update * (hidden - candidate)

    def forward(self, x: Tensor, hidden: Tensor) -> tuple[Tensor, Tensor]:
        """Runs a sequence.

        Args:
            x: Shared input (B, T, I) or per-member input (E, B, T, I).
            hidden: (E, layers, B, H).

        Returns:
            Top-layer outputs (E, B, T, H) and the final hidden state (E, layers, B, H).
        """
        batch, steps = x.shape[-3], x.shape[-2]
        layer_input = x.reshape(-1, x.shape[-1]) if x.dim() == 3 else x.flatten(1, 2)
        finals = []
        for layer in range(len(self.input_weights)):
            # input projections of all T steps in one matmul; only the recurrence loops over time
            gates = ensemble_linear(layer_input, self.input_weights[layer], self.input_biases[layer])
            gates = gates.view(gates.shape[0], batch, steps, -1)
            state = hidden[:, layer]
            outputs = []
            for t in range(steps):
                state = self._cell(layer, gates[:, :, t], state)
                outputs.append(state)
            finals.append(state)
            layer_input = torch.stack(outputs, dim=2).flatten(1, 2)
        return layer_input.view(-1, batch, steps, self.hidden_size), torch.stack(finals, dim=1)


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
            x = torch.cat([state, action.expand(members, *action.shape)], dim=-1).reshape(members * batch, 1, -1)
            outputs, hidden = self.gru(x, hidden)
            features = outputs[:, 0].reshape(members, batch, -1)
        elif self.config.backbone == "shared":
            outputs, hidden = self.gru(torch.cat([state, action], dim=-1).unsqueeze(1), hidden)
            features = outputs[:, 0]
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


def _mean_over_dims(values: Tensor, dims: Tensor | None) -> Tensor:
    """(E, B, D) -> (E, B): mean over the state dims selected by the (D,) bool mask ``dims`` (all when None)."""
    if dims is None:
        return values.mean(dim=-1)
    return (values * dims).sum(dim=-1) / dims.sum().clamp_min(1)


def _weighted_mean(per_sample: Tensor, weights: Tensor | None) -> Tensor:
    """per_sample (E, B) -> scalar: per-member weighted mean over B (bootstrap counts), then mean over E."""
    if weights is None:
        return per_sample.mean()
    if weights.shape != per_sample.shape:
        raise ValueError(
            f"bootstrap weights: expected shape (E, B) = {tuple(per_sample.shape)}, got {tuple(weights.shape)}"
        )
    return ((per_sample * weights).sum(dim=1) / weights.sum(dim=1).clamp_min(1e-8)).mean()


def gaussian_nll(
    prediction: Prediction, target: Tensor, weights: Tensor | None = None, dims: Tensor | None = None
) -> Tensor:
    """Gaussian negative log-likelihood per state dim, ``0.5 * ((y - mu) / sigma)^2 + log sigma + 0.5 * log(2 pi)``.

    Args:
        prediction: Members (E, B, D).
        target: Normalized target state. Shape: (B, D).
        weights: Optional per-(member, sample) bootstrap weights (E, B).
        dims: Optional (D,) bool mask of the state dims that count (the model's informative dims).

    Returns:
        Scalar: mean over D, weighted mean over B per member, mean over E.
    """
    z = (target - prediction.mean) * torch.exp(-prediction.log_std)
    nll = 0.5 * z.square() + prediction.log_std + 0.5 * _LOG_2PI
    return _weighted_mean(_mean_over_dims(nll, dims), weights)


def beta_nll(
    prediction: Prediction,
    target: Tensor,
    weights: Tensor | None = None,
    dims: Tensor | None = None,
    beta: float = 0.5,
) -> Tensor:
    """β-NLL (Seitzer et al., 2022): the Gaussian NLL per dim weighted by ``stop_grad(sigma^(2 beta))``.

    With plain NLL the mean's gradient is scaled by 1/sigma^2, so dims the model finds nearly deterministic
    (on Ant: contact forces that are zero almost always) shrink their sigma and dominate the gradient while the
    means of the others barely move. beta = 0.5 balances the two; beta = 1 gives the mean the MSE gradient.
    Reduced like :func:`gaussian_nll`.
    """
    z = (target - prediction.mean) * torch.exp(-prediction.log_std)
    nll = 0.5 * z.square() + prediction.log_std + 0.5 * _LOG_2PI
    weight = torch.exp(2.0 * beta * prediction.log_std).detach()
    return _weighted_mean(_mean_over_dims(nll * weight, dims), weights)


def mse(prediction: Prediction, target: Tensor, weights: Tensor | None = None, dims: Tensor | None = None) -> Tensor:
    """Squared error of every member's mean, reduced like :func:`gaussian_nll`. target (B, D), weights (E, B)."""
    return _weighted_mean(_mean_over_dims((target - prediction.mean).square(), dims), weights)


def state_loss(
    prediction: Prediction,
    target: Tensor,
    kind: StateLoss = "nll",
    weights: Tensor | None = None,
    dims: Tensor | None = None,
) -> Tensor:
    """The state term of one predicted step: :func:`gaussian_nll` (``nll``), :func:`beta_nll` or :func:`mse`.

    Args:
        prediction: Members (E, B, D).
        target: Normalized target state (B, D).
        kind: ``nll``, ``beta_nll`` (beta 0.5) or ``mse``.
        weights: Optional bootstrap weights (E, B).
        dims: Optional (D,) bool mask of the state dims that count.
    """
    if kind == "beta_nll":
        return beta_nll(prediction, target, weights, dims)
    return (gaussian_nll if kind == "nll" else mse)(prediction, target, weights, dims)


def auxiliary_losses(
    prediction: Prediction,
    target_termination: Tensor | None = None,
    target_contacts: Tensor | None = None,
    weights: Tensor | None = None,
) -> dict[str, Tensor]:
    """Named auxiliary terms (BCE with logits, reduced like the state term) of one predicted step.

    Args:
        prediction: Members with ``termination_logit`` (E, B) and/or ``contact_logits`` (E, B, C).
        target_termination: (B,) bool/float; used when the model has a termination head.
        target_contacts: (B, C) in {0, 1}; used when the model has a contact head.
        weights: Optional bootstrap weights (E, B).

    Returns:
        ``termination`` and/or ``contacts`` scalars, only for heads that exist and targets that are given.
    """
    losses = {}
    if prediction.termination_logit is not None and target_termination is not None:
        target = target_termination.to(prediction.termination_logit.dtype).expand_as(prediction.termination_logit)
        bce = F.binary_cross_entropy_with_logits(prediction.termination_logit, target, reduction="none")
        losses["termination"] = _weighted_mean(bce, weights)
    if prediction.contact_logits is not None and target_contacts is not None:
        target = target_contacts.to(prediction.contact_logits.dtype).expand_as(prediction.contact_logits)
        bce = F.binary_cross_entropy_with_logits(prediction.contact_logits, target, reduction="none")
        losses["contacts"] = _weighted_mean(bce.mean(dim=-1), weights)
    return losses
