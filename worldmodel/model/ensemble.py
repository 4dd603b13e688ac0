"""Batched building blocks of the ensemble: E linear layers or E GRUs computed as one batched matmul.

Every member has its own parameters, stacked along a leading member axis E, so the E members of
:class:`~worldmodel.model.network.WorldModel` cost one ``baddbmm`` per layer instead of a Python loop over members.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn

# Output widths are padded to a multiple of this many floats for the matmul and sliced back: an odd width runs
# the batched matmul far below peak (Ant's 211 outputs at N = 4096: 21 ms, padded to 216: 14 ms; BENCHMARKS.md).
_WIDTH_ALIGN = 8
# On the CPU a batched matmul parallelizes over its E members, so E = 5 on 2 threads leaves a thread idle for a
# fifth of the time; rows are split so that the member count times the split is a multiple of the threads,
# where each piece keeps at least this many rows (smaller pieces lose more than the balance gains).
_MIN_SPLIT_ROWS = 512


def ensemble_linear(x: Tensor, weight: Tensor, bias: Tensor) -> Tensor:
    """Applies E affine maps at once.

    Args:
        x: Per-member input (E, N, I), or one input shared by all members (N, I) (a single mm).
        weight: (E, I, O).
        bias: (E, 1, O).

    Returns:
        (E, N, O).
    """
    members, inputs, outputs = weight.shape
    pad = -outputs % _WIDTH_ALIGN
    if pad:
        weight, bias = F.pad(weight, (0, pad)), F.pad(bias, (0, pad))
    width = outputs + pad
    if x.dim() == 2:
        flat = x @ weight.transpose(0, 1).reshape(inputs, members * width)
        out = flat.view(-1, members, width).transpose(0, 1) + bias
    else:
        out = _batched_affine(x, weight, bias)
    return out[..., :outputs] if pad else out


def _batched_affine(x: Tensor, weight: Tensor, bias: Tensor) -> Tensor:
    """``baddbmm`` of (E, N, I) by (E, I, O), rows split into k pieces per member where that balances threads."""
    members, rows = x.shape[0], x.shape[1]
    if torch.compiler.is_compiling():  # torch.get_num_threads() would break the graph; the compiler schedules it
        return torch.baddbmm(bias, x, weight)
    threads = torch.get_num_threads() if x.device.type == "cpu" else 1
    split = threads // math.gcd(members, threads)
    if split == 1 or rows % split or rows // split < _MIN_SPLIT_ROWS:
        return torch.baddbmm(bias, x, weight)
    pieces = x.reshape(members * split, rows // split, x.shape[2])
    weight = weight.unsqueeze(1).expand(-1, split, -1, -1).flatten(0, 1)
    bias = bias.unsqueeze(1).expand(-1, split, -1, -1).flatten(0, 1)
    return torch.baddbmm(bias, pieces, weight).view(members, rows, -1)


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


def _recurrence(
    input_gates: Tensor, initial: Tensor, weight: Tensor, bias: Tensor, keep: bool
) -> tuple[Tensor, list[Tensor]]:
    """One GRU layer over T steps (PyTorch's gate equations); each step of all E members is one ``baddbmm``.

    Args:
        input_gates: Input projections with their bias, time-major. Shape: (E, T, B, 3H).
        initial: Hidden state before step 0. Shape: (E, B, H).
        weight: Recurrent weights. Shape: (E, H, 3H).
        bias: Recurrent bias. Shape: (E, 1, 3H).
        keep: Whether to keep what the backward pass reads: the reset and update gates (E, T, B, 2H), the
            candidates (E, T, B, H) and the recurrent part of the candidate (E, T, B, H), written in place as
            they are computed.

    Returns:
        The hidden states after every step (E, T, B, H) and the kept tensors (empty unless ``keep``).
    """
    members, steps, batch, _ = input_gates.shape
    size = initial.shape[-1]
    outputs = input_gates.new_empty(members, steps, batch, size)
    kept = []
    if keep:
        kept = [input_gates.new_empty(members, steps, batch, width) for width in (2 * size, size, size)]
    state = initial
    for t in range(steps):
        gates_slot, candidate_slot, recurrent_slot = (tensor[:, t] for tensor in kept) if keep else (None,) * 3
        hidden_gates = torch.baddbmm(bias, state, weight)
        step_inputs = input_gates[:, t]
        reset_update = torch.add(step_inputs[..., : 2 * size], hidden_gates[..., : 2 * size], out=gates_slot)
        reset, update = reset_update.sigmoid_().split(size, dim=-1)
        recurrent = hidden_gates[..., 2 * size :]
        candidate = torch.addcmul(step_inputs[..., 2 * size :], reset, recurrent, out=candidate_slot).tanh_()
        if keep:
            recurrent_slot.copy_(recurrent)
        state = torch.addcmul(candidate, update, state - candidate, out=outputs[:, t])
    return outputs, kept


def _recurrence_backward(
    grad_outputs: Tensor,
    grad_final: Tensor,
    gates_layout: tuple[torch.Size, tuple[int, ...]],
    initial: Tensor,
    weight: Tensor,
    *saved: Tensor,
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Gradients of :func:`_recurrence` in one reverse loop over time.

    With ``h' = n + z (h - n)``, ``n = tanh(x_n + r g_n)``, ``r, z = sigmoid(x + g)`` (``x`` the input gates,
    ``g`` the recurrent ones): ``dn = dh' (1 - z)``, ``da_n = dn (1 - n^2)``, ``dg = [dr r (1 - r), dz z (1 - z),
    da_n r]`` with ``dr = da_n g_n`` and ``dz = dh' (h - n)``; ``dx`` is ``dg`` with ``da_n`` in place of
    ``da_n r``. The weight gradient is accumulated per step (a ``baddbmm`` over B rows runs as close to peak as
    one over T x B rows, and needs no (E, T, B, 3H) buffer).

    Args:
        grad_outputs: Gradient of the hidden states after every step. Shape: (E, T, B, H).
        grad_final: Gradient of the final state (a separate output of :class:`_GRULayer`). Shape: (E, B, H).
        gates_layout: Size and strides of the forward's input gates; their gradient is laid out the same way,
            so that the input projection's backward needs no copy (a shared input's gates are member-interleaved).
        initial, weight: As in :func:`_recurrence`.
        *saved: The hidden states after every step and the tensors :func:`_recurrence` kept.

    Returns:
        Gradients of the input gates (E, T, B, 3H), the initial state (E, B, H), the weight (E, H, 3H) and the
        bias (E, 1, 3H).
    """
    outputs, gates, candidates, recurrents = saved
    size = initial.shape[-1]
    grad_input_gates = torch.empty_strided(*gates_layout, dtype=initial.dtype, device=initial.device)
    grad_hidden_gates = initial.new_empty(*initial.shape[:-1], 3 * size)
    grad_weight, grad_bias = torch.zeros_like(weight), weight.new_zeros(weight.shape[0], 1, 3 * size)
    weight_t = weight.transpose(1, 2)
    grad_state = grad_final.clone()
    for t in reversed(range(outputs.shape[1])):
        grad_state += grad_outputs[:, t]
        previous = outputs[:, t - 1] if t else initial
        reset_update, candidate, step_grads = gates[:, t], candidates[:, t], grad_input_gates[:, t]
        reset, update = reset_update.split(size, dim=-1)
        through_update = grad_state * update
        grad_candidate = grad_state - through_update
        grad_candidate_input = torch.addcmul(
            grad_candidate, grad_candidate * candidate, candidate, value=-1, out=step_grads[..., 2 * size :]
        )
        torch.mul(grad_candidate_input, reset, out=grad_hidden_gates[..., 2 * size :])
        # dr and dz, then times the sigmoid's slope s (1 - s)
        gate_grads = torch.cat([grad_candidate_input * recurrents[:, t], grad_state * (previous - candidate)], dim=-1)
        sigmoid_slope = torch.addcmul(reset_update, reset_update, reset_update, value=-1)
        torch.mul(gate_grads, sigmoid_slope, out=grad_hidden_gates[..., : 2 * size])
        step_grads[..., : 2 * size] = grad_hidden_gates[..., : 2 * size]
        grad_weight.baddbmm_(previous.transpose(1, 2), grad_hidden_gates)
        grad_bias += grad_hidden_gates.sum(dim=1, keepdim=True)
        grad_state = torch.baddbmm(through_update, grad_hidden_gates, weight_t)
    return grad_input_gates, grad_state, grad_weight, grad_bias


class _GRULayer(torch.autograd.Function):
    """:func:`_recurrence` with a hand-written backward. Recorded by autograd, every step's slice of the input
    gates would zero-fill a whole (E, T, B, 3H) gradient (quadratic in T) and keep ~10 ops per step; by hand the
    paper model's independent-backbone training step takes a third of that time (BENCHMARKS.md)."""

    @staticmethod
    def forward(ctx, input_gates: Tensor, initial: Tensor, weight: Tensor, bias: Tensor) -> tuple[Tensor, Tensor]:
        outputs, kept = _recurrence(input_gates, initial, weight, bias, keep=True)
        ctx.gates_layout = (input_gates.shape, input_gates.stride())
        ctx.save_for_backward(initial, weight, outputs, *kept)
        # the final state as an output of its own: its gradient arrives without a zero-filled (E, T, B, H)
        return outputs, outputs[:, -1].clone()

    @staticmethod
    def backward(ctx, grad_outputs: Tensor, grad_final: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        return _recurrence_backward(grad_outputs, grad_final, ctx.gates_layout, *ctx.saved_tensors)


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

    def forward(self, x: Tensor, hidden: Tensor) -> tuple[Tensor, Tensor]:
        """Runs a sequence.

        Args:
            x: Shared input (B, T, I) or per-member input (E, B, T, I).
            hidden: (E, layers, B, H).

        Returns:
            Top-layer outputs (E, B, T, H) and the final hidden state (E, layers, B, H).
        """
        batch, steps = x.shape[-3], x.shape[-2]
        # time-major rows (T x B), so that each step's gates and states are one block per member
        layer_input = x.transpose(-3, -2).reshape(*x.shape[:-3], steps * batch, x.shape[-1])
        finals = []
        for layer in range(len(self.input_weights)):
            # input projections of all T steps in one matmul; only the recurrence loops over time
            gates = ensemble_linear(layer_input, self.input_weights[layer], self.input_biases[layer])
            gates = gates.view(gates.shape[0], steps, batch, -1)
            recurrence = (gates, hidden[:, layer], self.hidden_weights[layer], self.hidden_biases[layer])
            if torch.is_grad_enabled() and any(tensor.requires_grad for tensor in recurrence):
                outputs, final = _GRULayer.apply(*recurrence)
            else:
                outputs = _recurrence(*recurrence, keep=False)[0]
                final = outputs[:, -1]
            finals.append(final)
            layer_input = outputs.flatten(1, 2)
        return outputs.transpose(1, 2), torch.stack(finals, dim=1)
