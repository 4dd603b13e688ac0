from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F
from torch.utils.flop_counter import FlopCounterMode

from worldmodel.base.errors import ConfigError
from worldmodel.model import ensemble
from worldmodel.model.flops import ModelFlops, gru_step_flops, training_flops
from worldmodel.model.losses import auxiliary_losses, gaussian_nll, mse, state_loss
from worldmodel.model.network import ModelConfig, WorldModel, gru_step
from worldmodel.model.uncertainty import epistemic

D, A, C, B, T = 5, 3, 2, 4, 6
VARIANTS = {
    "ensemble": ModelConfig(hidden_size=16, num_layers=2, num_heads=3, head_hidden=[12, 12]),
    "independent": ModelConfig(backbone="independent", hidden_size=16, num_layers=2, num_heads=3, head_hidden=[12, 12]),
    "mc_dropout": ModelConfig(kind="mc_dropout", hidden_size=16, num_heads=3, head_hidden=[12, 12], dropout_passes=4),
    "per_head": ModelConfig(feedback="per_head", hidden_size=16, num_layers=2, num_heads=3, head_hidden=[12, 12]),
}


def _model(name: str, aux: bool = True) -> WorldModel:
    torch.manual_seed(0)
    return WorldModel(VARIANTS[name], D, A, contact_dim=C if aux else 0, has_termination=aux)


def _history(batch: int = B, steps: int = T) -> tuple[torch.Tensor, torch.Tensor]:
    generator = torch.Generator().manual_seed(1)
    return torch.randn(batch, steps, D, generator=generator), torch.randn(batch, steps, A, generator=generator)


@pytest.mark.parametrize("name", list(VARIANTS))
@pytest.mark.parametrize("aux", [True, False])
def test_shapes_and_dtypes(name: str, aux: bool) -> None:
    model = _model(name, aux)
    states, actions = _history()
    prediction, hidden = model.encode(states, actions)
    members = model.num_members
    assert members == (4 if name == "mc_dropout" else 3)
    assert prediction.mean.shape == prediction.log_std.shape == (members, B, D)
    assert prediction.mean.dtype == prediction.log_std.dtype == torch.float32
    if aux:
        assert prediction.termination_logit.shape == (members, B)
        assert prediction.contact_logits.shape == (members, B, C)
    else:
        assert prediction.termination_logit is None and prediction.contact_logits is None
    expected_hidden = (2, B, 16) if name != "independent" else (3, 2, B, 16)
    assert hidden.shape == model.initial_hidden(B).shape == expected_hidden
    feedback = model.feedback_state(prediction)
    per_member = name in ("independent", "per_head")
    assert feedback.shape == ((3, B, D) if per_member else (B, D))
    prediction, new_hidden = model.step(hidden, feedback, actions[:, 0])
    assert prediction.mean.shape == (members, B, D)
    # per_head splits the shared history's hidden state into one stream per head: (layers, E x B, H).
    assert new_hidden.shape == ((2, 3 * B, 16) if name == "per_head" else hidden.shape)


def test_per_head_streams_equal_separate_rollouts_of_each_head() -> None:
    """per_head feedback = running the shared GRU once per head on that head's own predictions."""
    model = _model("per_head")
    states, actions = _history()
    prediction, hidden = model.encode(states, actions)
    streams, _ = model.step(hidden, model.feedback_state(prediction), actions[:, 0])
    for head in range(3):
        outputs, _ = model.gru(torch.cat([prediction.mean[head], actions[:, 0]], dim=-1).unsqueeze(1), hidden)
        reference = model._predict(outputs[:, 0], prediction.mean[head])
        torch.testing.assert_close(streams.mean[head], reference.mean[head])


def test_heads_equal_per_head_reference_loop() -> None:
    model = _model("ensemble")
    states, actions = _history()
    prediction, _ = model.encode(states, actions)
    outputs, _ = model.gru(torch.cat([states, actions], dim=-1))
    features = outputs[:, -1]
    for e in range(model.num_members):
        x = features
        for i, layer in enumerate(model.head):
            x = x @ layer.weight[e] + layer.bias[e, 0]
            if i < len(model.head) - 1:
                x = F.elu(x)
        torch.testing.assert_close(prediction.mean[e], states[:, -1] + x[:, :D])
        torch.testing.assert_close(prediction.termination_logit[e], x[:, 2 * D])
        torch.testing.assert_close(prediction.contact_logits[e], x[:, 2 * D + 1 :])


def test_independent_backbone_equals_per_member_gru() -> None:
    model = _model("independent")
    states, actions = _history()
    x = torch.cat([states, actions], dim=-1)
    _, hidden = model.encode(states, actions)
    gru = model.gru
    for e in range(model.num_members):
        reference = torch.nn.GRU(D + A, 16, 2, batch_first=True)
        with torch.no_grad():
            for layer in range(2):
                getattr(reference, f"weight_ih_l{layer}").copy_(gru.input_weights[layer][e].T)
                getattr(reference, f"weight_hh_l{layer}").copy_(gru.hidden_weights[layer][e].T)
                getattr(reference, f"bias_ih_l{layer}").copy_(gru.input_biases[layer][e, 0])
                getattr(reference, f"bias_hh_l{layer}").copy_(gru.hidden_biases[layer][e, 0])
        _, expected = reference(x)
        torch.testing.assert_close(hidden[e], expected)


@pytest.mark.parametrize("name", ["ensemble", "independent"])
def test_hidden_is_explicit_and_encode_matches_steps(name: str) -> None:
    model = _model(name)
    states, actions = _history()
    full, _ = model.encode(states, actions)
    _, hidden = model.encode(states[:, :-1], actions[:, :-1])
    first, after_first = model.step(hidden, states[:, -1], actions[:, -1])
    second, after_second = model.step(hidden, states[:, -1], actions[:, -1])
    torch.testing.assert_close(first.mean, second.mean)
    torch.testing.assert_close(after_first, after_second)
    torch.testing.assert_close(first.mean, full.mean, rtol=1e-5, atol=1e-5)
    assert not any(t is hidden for t in model.state_dict().values())


def test_gru_step_is_one_step_of_the_gru() -> None:
    torch.manual_seed(0)
    gru = torch.nn.GRU(7, 16, num_layers=2, batch_first=True)
    x, hidden = torch.randn(5, 7), torch.randn(2, 5, 16)
    _, expected = gru(x.unsqueeze(1), hidden)
    # the same gate equations; nn.GRU's fused kernel rounds its sums differently (float32, a few ulps)
    torch.testing.assert_close(gru_step(gru, x, hidden), expected, rtol=1e-5, atol=1e-6)


def test_step_rejects_bad_shapes() -> None:
    model = _model("ensemble")
    hidden = model.initial_hidden(B)
    with pytest.raises(ValueError, match="step: expected state"):
        model.step(hidden, torch.zeros(3, B, D), torch.zeros(B, A))
    with pytest.raises(ValueError, match="encode: expected states"):
        model.encode(torch.zeros(B, T, D + 1), torch.zeros(B, T, A))


def test_log_std_is_softly_bounded() -> None:
    config = ModelConfig(hidden_size=8, num_layers=1, num_heads=2, head_hidden=[8], min_log_std=-3.0, max_log_std=1.0)
    model = WorldModel(config, D, A)
    with torch.no_grad():
        model.head[-1].bias[..., D : 2 * D] = 1e4
        states, actions = _history()
        high, _ = model.encode(states, actions)
        model.head[-1].bias[..., D : 2 * D] = -1e4
        low, _ = model.encode(states, actions)
    assert high.log_std.max() <= 1.0 and high.log_std.min() > 0.9
    assert low.log_std.min() >= -3.0 - 1.01 * math.exp(-4.0) and low.log_std.max() < -2.9


def test_mc_dropout_passes_differ_and_are_seeded() -> None:
    model = _model("mc_dropout")
    states, actions = _history()
    torch.manual_seed(3)
    first, _ = model.encode(states, actions)
    torch.manual_seed(3)
    again, _ = model.encode(states, actions)
    model.eval()  # dropout stays active at inference
    torch.manual_seed(4)
    other, _ = model.encode(states, actions)
    torch.testing.assert_close(first.mean, again.mean)
    assert (epistemic(first) > 0).all()
    assert not torch.allclose(first.mean, other.mean)


def test_mc_dropout_width_matches_ensemble_capacity() -> None:
    ensemble = WorldModel(ModelConfig(), 45, 12)
    dropout = WorldModel(ModelConfig(kind="mc_dropout"), 45, 12)
    head_params = [sum(p.numel() for p in m.head.parameters()) for m in (ensemble, dropout)]
    assert abs(head_params[1] / head_params[0] - 1) < 0.01
    assert dropout.num_members == 10


def test_config_validation() -> None:
    with pytest.raises(ConfigError, match="backbone=shared"):
        ModelConfig(kind="mc_dropout", backbone="independent")
    with pytest.raises(ConfigError, match="activation"):
        ModelConfig(activation="tanh")  # type: ignore[arg-type]  # invalid on purpose
    with pytest.raises(ConfigError, match="min_log_std"):
        ModelConfig(min_log_std=3.0)


def test_losses_match_hand_computation() -> None:
    model = _model("ensemble")
    states, actions = _history()
    prediction, _ = model.encode(states, actions)
    target = torch.randn(B, D)
    normal = torch.distributions.Normal(prediction.mean, prediction.log_std.exp())
    torch.testing.assert_close(gaussian_nll(prediction, target), -normal.log_prob(target).mean())
    weights = torch.zeros(3, B)
    weights[:, 0] = 2.0
    head_nll = -normal.log_prob(target).mean(dim=-1)[:, 0].mean()
    torch.testing.assert_close(gaussian_nll(prediction, target, weights), head_nll)
    torch.testing.assert_close(mse(prediction, target), (prediction.mean - target).square().mean())
    torch.testing.assert_close(state_loss(prediction, target, "mse", weights), mse(prediction, target, weights))
    terminated = torch.tensor([True, False, False, False])
    losses = auxiliary_losses(prediction, terminated, torch.ones(B, C), weights)
    assert set(losses) == {"termination", "contacts"}
    expected = F.binary_cross_entropy_with_logits(prediction.termination_logit[:, 0], torch.ones(3))
    torch.testing.assert_close(losses["termination"], expected)
    assert auxiliary_losses(prediction) == {}


@pytest.mark.parametrize("name", list(VARIANTS))
def test_analytic_flops_match_flop_counter(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    # The analytic counts are the model's own matmuls; the zero columns that pad an output width for speed
    # are not model FLOPs, so the counter runs without padding (test_padded_width_gives_the_same_numbers).
    monkeypatch.setattr(ensemble, "_WIDTH_ALIGN", 1)
    model = _model(name)
    flops = ModelFlops.of(model)
    states, actions = _history()
    with FlopCounterMode(display=False) as counter:
        prediction, hidden = model.encode(states, actions)
    assert counter.get_total_flops() == B * flops.encode(T)  # exact: both count matmuls only
    with FlopCounterMode(display=False) as counter:
        model.step(hidden, model.feedback_state(prediction), actions[:, 0])
    assert counter.get_total_flops() == B * flops.step()
    assert flops.window_training(T, 3) == 3 * (flops.encode(T) + 2 * flops.step())
    assert training_flops(model, 10, T, 3) == 10 * flops.window_training(T, 3)
    assert gru_step_flops(D + A, 16, 1) == 2 * 3 * ((D + A) * 16 + 16 * 16)


@pytest.mark.parametrize("rows", [3, 1024])
@pytest.mark.parametrize("shared", [True, False])
def test_padded_width_gives_the_same_numbers(rows: int, shared: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    generator = torch.Generator().manual_seed(0)
    weight = torch.randn(5, 16, 11, generator=generator)  # 11 outputs: padded to 16
    bias = torch.randn(5, 1, 11, generator=generator)
    x = torch.randn(rows, 16, generator=generator) if shared else torch.randn(5, rows, 16, generator=generator)
    padded = ensemble.ensemble_linear(x, weight, bias)
    monkeypatch.setattr(ensemble, "_WIDTH_ALIGN", 1)
    monkeypatch.setattr(torch, "get_num_threads", lambda: 1)  # no row split either: the plain baddbmm
    plain = ensemble.ensemble_linear(x, weight, bias)
    assert padded.shape == plain.shape == (5, rows, 11)
    # the same products, but the BLAS may block a padded or split matmul differently: float32 sums of 16 products
    # of size ~4 then differ in their last bits (seen: 1.7e-6), far below any modelled effect
    torch.testing.assert_close(padded, plain, rtol=1e-5, atol=1e-5)


def _linear_system(n: int, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    a_matrix = torch.tensor([[0.9, 0.2, 0.0], [-0.2, 0.9, 0.1], [0.0, -0.1, 0.8]])
    b_matrix = torch.tensor([[0.5, 0.0], [0.0, 0.3], [0.2, -0.4]])
    states = torch.rand(n, 1, 3, generator=generator) * 2 - 1
    actions = torch.rand(n, 1, 2, generator=generator) * 2 - 1
    return states, actions, states[:, 0] @ a_matrix.T + actions[:, 0] @ b_matrix.T


def _fit(model: WorldModel, states, actions, targets, steps: int) -> None:
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
    for _ in range(steps):
        prediction, _ = model.encode(states, actions)
        loss = mse(prediction, targets)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()


def test_learns_linear_system_far_below_mean_floor() -> None:
    torch.manual_seed(0)
    generator = torch.Generator().manual_seed(0)
    model = WorldModel(ModelConfig(hidden_size=32, num_layers=1, num_heads=3, head_hidden=[32]), 3, 2)
    states, actions, targets = _linear_system(256, generator)
    _fit(model, states, actions, targets, steps=300)
    test_states, test_actions, test_targets = _linear_system(256, generator)
    with torch.no_grad():
        prediction, _ = model.encode(test_states, test_actions)
    floor = (test_targets - targets.mean(dim=0)).square().mean()
    error = (model.feedback_state(prediction) - test_targets).square().mean()
    assert error < 0.02 * floor, (error.item(), floor.item())


def test_disagreement_higher_off_data() -> None:
    torch.manual_seed(0)
    generator = torch.Generator().manual_seed(1)
    model = WorldModel(ModelConfig(hidden_size=32, num_layers=1, num_heads=5, head_hidden=[32]), 3, 2)
    states, actions, targets = _linear_system(256, generator)
    _fit(model, states, actions, targets, steps=120)
    with torch.no_grad():
        on_data, _ = model.encode(states, actions)
        off_data, _ = model.encode(states * 6 + 8, actions * 6)
    assert epistemic(off_data).mean() > 10 * epistemic(on_data).mean()
