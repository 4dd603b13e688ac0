"""Batched building blocks of the ensemble: E linear layers or E GRUs computed as one batched matmul.

Every member has its own parameters, stacked along a leading member axis E, so the E members of
:class:`~worldmodel.model.WorldModel` cost one ``baddbmm`` per layer instead of a Python loop over members.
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
