"""BatchedGRU against E separate ``torch.nn.GRU`` modules holding the same weights: outputs, final hidden state and
every gradient (input, initial hidden state, parameters), for a shared and a per-member input."""

from __future__ import annotations

import pytest
import torch

from worldmodel.model.ensemble import BatchedGRU

E, B, T, INPUT, H, LAYERS = 3, 4, 6, 5, 7, 2


# BatchedGRU's parameter lists and the nn.GRU parameter that holds the same numbers per member and layer
_NN_GRU_NAMES = {
    "input_weights": "weight_ih",
    "input_biases": "bias_ih",
    "hidden_weights": "weight_hh",
    "hidden_biases": "bias_hh",
}


def _as_nn_gru_layout(name: str, tensor: torch.Tensor) -> torch.Tensor:
    """One member's BatchedGRU weight (in, 3H) or bias (1, 3H) in nn.GRU's layout (3H, in) or (3H,)."""
    return tensor.T if name.endswith("weights") else tensor[0]


def _references(gru: BatchedGRU) -> list[torch.nn.GRU]:
    """One ``nn.GRU`` per member holding that member's weights."""
    references = []
    for member in range(E):
        reference = torch.nn.GRU(INPUT, H, LAYERS, batch_first=True).to(gru.input_weights[0].dtype)
        with torch.no_grad():
            for name, parameter in gru.named_parameters():
                params, layer = name.split(".")
                target = getattr(reference, f"{_NN_GRU_NAMES[params]}_l{layer}")
                target.copy_(_as_nn_gru_layout(params, parameter[member]))
        references.append(reference)
    return references


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
@pytest.mark.parametrize("shared_input", [True, False])
def test_outputs_hidden_and_gradients_equal_separate_nn_grus(dtype: torch.dtype, shared_input: bool) -> None:
    torch.manual_seed(0)
    gru = BatchedGRU(E, INPUT, H, LAYERS).to(dtype)
    references = _references(gru)
    x = torch.randn((B, T, INPUT) if shared_input else (E, B, T, INPUT), dtype=dtype, requires_grad=True)
    hidden = torch.randn(E, LAYERS, B, H, dtype=dtype, requires_grad=True)
    # random weights on every output and on the final state, so each gradient path is exercised
    output_weights = torch.randn(E, B, T, H, dtype=dtype)
    final_weights = torch.randn(E, LAYERS, B, H, dtype=dtype)

    outputs, final = gru(x, hidden)
    ((outputs * output_weights).sum() + (final * final_weights).sum()).backward()

    x_reference = x.detach().clone().requires_grad_(True)
    hidden_reference = hidden.detach().clone().requires_grad_(True)
    expected_outputs, expected_final, loss = [], [], 0.0
    for member, reference in enumerate(references):
        member_input = x_reference if shared_input else x_reference[member]
        out, last = reference(member_input, hidden_reference[member].contiguous())
        expected_outputs.append(out)
        expected_final.append(last)
        loss = loss + (out * output_weights[member]).sum() + (last * final_weights[member]).sum()
    loss.backward()

    # float64: only the rounding of different summation orders remains (~1e-15), so a wrong term in the gate
    # equations or their derivatives cannot hide; float32: nn.GRU's fused kernel and the batched matmuls round
    # differently, ~1e-7 relative per op over T x LAYERS steps, well inside 1e-5.
    tolerance = {"rtol": 1e-10, "atol": 1e-12} if dtype == torch.float64 else {"rtol": 1e-5, "atol": 1e-5}
    torch.testing.assert_close(outputs, torch.stack(expected_outputs), **tolerance)
    torch.testing.assert_close(final, torch.stack(expected_final), **tolerance)
    torch.testing.assert_close(x.grad, x_reference.grad, **tolerance)
    torch.testing.assert_close(hidden.grad, hidden_reference.grad, **tolerance)
    for name, parameter in gru.named_parameters():
        params, layer = name.split(".")
        for member, reference in enumerate(references):
            expected = getattr(reference, f"{_NN_GRU_NAMES[params]}_l{layer}").grad
            torch.testing.assert_close(_as_nn_gru_layout(params, parameter.grad[member]), expected, **tolerance)


def test_without_gradients_the_same_numbers_and_steps_chain() -> None:
    torch.manual_seed(1)
    gru = BatchedGRU(E, INPUT, H, LAYERS)
    x = torch.randn(E, B, T, INPUT)
    hidden = torch.randn(E, LAYERS, B, H)
    with_graph = gru(x, hidden)
    with torch.no_grad():
        without_graph = gru(x, hidden)
    # the same ops, but with a graph they write into strided slices of the saved tensors, where the vectorized
    # sigmoid and tanh hand a different set of elements to their scalar tail: an ulp apart (float32 ~1e-7)
    ulps = {"rtol": 1e-6, "atol": 1e-6}
    torch.testing.assert_close(with_graph[0], without_graph[0], **ulps)
    torch.testing.assert_close(with_graph[1], without_graph[1], **ulps)
    state = hidden
    with torch.inference_mode():
        for t in range(T):
            step_output, state = gru(x[:, :, t : t + 1], state)
            torch.testing.assert_close(step_output[:, :, 0], without_graph[0][:, :, t], **ulps)
    torch.testing.assert_close(state, without_graph[1], **ulps)
