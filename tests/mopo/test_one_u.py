"""One u: the imagination's per-step uncertainty is the trainer's / validation's at the same forecast step, and u_ref.

The same real histories and data actions go through :func:`worldmodel.rollout.autoregressive_rollout` (what the
trainer's truncation, the validation and the calibration measure) and through the :class:`ImaginationEnv` (the
policy's actions replaced by the data actions); at every forecast step the per-env u and its batch mean agree.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
from pathlib import Path

import pytest
import torch

from mopo.imagination import ImaginationEnv
from mopo.imagination_config import ImaginationConfig
from mopo.starts import start_rows
from worldmodel.checkpoint import LoadedWorldModel
from worldmodel.errors import ConfigError
from worldmodel.model import WorldModel
from worldmodel.reference import DEFINITION, measure_reference, reference_uncertainty
from worldmodel.rollout import autoregressive_rollout
from worldmodel.uncertainty import epistemic

STEPS = 6
NUM_ENVS = 8


def small_step_model(world_model: LoadedWorldModel, **changes: object) -> LoadedWorldModel:
    """A random-weight model of the given architecture whose residuals are scaled by 0.1, so that 6 imagined steps
    stay near the real start states (no task terminations) while the members still disagree; the data's constant dims
    (Ant-v5's 24 always-zero contact forces) held, as the trainer holds them."""
    torch.manual_seed(0)
    meta = world_model.meta
    config = dataclasses.replace(world_model.model.config, **changes)
    model = WorldModel(config, meta.state_dim, meta.action_dim, meta.contact_dim, meta.has_termination).eval()
    model.fix_dims(world_model.normalizer.constant_state_dims)
    with torch.no_grad():
        model.head[-1].weight.mul_(0.1)
    loaded = copy.copy(world_model)
    loaded.model = model
    return loaded


def same_inputs(train_windows, task):
    """Spans of history + STEPS rows (normalized) and their data actions clipped to the action box (raw)."""
    history = train_windows.history
    starts = start_rows(train_windows.dataset, train_windows.segment_ids, history + STEPS)
    spans = train_windows.rows(starts[:: max(1, starts.size // NUM_ENVS)][:NUM_ENVS], history + STEPS)
    low, high = task.action_bounds("cpu")
    actions = torch.clamp(train_windows.normalizer.denormalize_actions(spans.actions), low, high)
    return spans, actions


def trainer_u(loaded: LoadedWorldModel, spans, actions: torch.Tensor, history: int):
    """Per-window u (STEPS, B) and the rollout's own batch means (STEPS,) of the trainer's rollout."""
    per_window: list[torch.Tensor] = []
    stats = autoregressive_rollout(
        loaded.model,
        spans.states,
        loaded.normalizer.normalize_actions(actions),
        history,
        STEPS,
        on_step=lambda step, prediction, row: per_window.append(epistemic(prediction, loaded.model.uncertainty_dims)),
        record_uncertainty=True,
    )
    return torch.stack(per_window), torch.tensor(stats.batch_uncertainty)


def imagined_u(loaded: LoadedWorldModel, task, train_windows, spans, actions: torch.Tensor, prediction: str):
    """Per-env u (STEPS, N) and the logged batch means (STEPS,) of the imagination on the same inputs."""
    history = train_windows.history
    config = ImaginationConfig(
        num_envs=NUM_ENVS,
        episode_length=50,
        history=history,
        device="cpu",
        range_margin=math.inf,
        prediction=prediction,
    )
    env = ImaginationEnv(config, loaded, task, train_windows)
    env.reset(histories=train_windows.rows(spans.index.numpy(), history))
    per_env, logged = [], []
    for step in range(STEPS):
        _, _, dones, extras = env.step(actions[:, history - 1 + step])
        assert not dones.any()  # an env that reset would start a new history
        per_env.append(extras["uncertainty_per_env"])
        logged.append(extras["log"]["/imagination/batch_mean_uncertainty_disagreement"])
    return torch.stack(per_env), torch.stack(logged), env


@pytest.mark.parametrize(
    ("changes", "prediction", "rollout_state"),
    [
        ({"feedback": "per_head"}, "random_head", "member_streams"),
        ({"feedback": "per_head"}, "mean", "member_streams"),
        ({"backbone": "independent"}, "random_head", "member_streams"),
        ({"feedback": "mean"}, "mean", "one_stream"),
        ({"feedback": "per_head", "uncertainty_dims": "informative"}, "random_head", "member_streams"),
    ],
)
def test_imagined_u_is_the_trainers_u(world_model, task, train_windows, changes, prediction, rollout_state) -> None:
    loaded = small_step_model(world_model, **changes)
    spans, actions = same_inputs(train_windows, task)
    expected, expected_batch = trainer_u(loaded, spans, actions, train_windows.history)
    got, got_batch, env = imagined_u(loaded, task, train_windows, spans, actions, prediction)
    assert env.describe()["rollout_state"] == rollout_state
    # Float tolerance: the trainer encodes all H history pairs in one GRU call, the imagination H - 1 and then one
    # step (same recurrence, other summation order), and a one-stream model is fed its state after a z-score round
    # trip; both differ from the trainer's inputs by float32 rounding only (~1e-7 relative).
    torch.testing.assert_close(got, expected, rtol=1e-4, atol=1e-10)
    torch.testing.assert_close(got_batch, expected_batch, rtol=1e-4, atol=1e-10)
    torch.testing.assert_close(got.mean(dim=1), got_batch)  # the logged u is the batch mean of the per-env u
    assert (got[1:] > 0).all()


def test_informative_u_leaves_the_always_zero_dims_out(world_model, task, train_windows) -> None:
    # Ant-v5's 105 dims hold contact forces that are always zero (24 in the quick data; more in this tiny one): held
    # constant, the members agree on them exactly, so u over all D dims is u over the I others times I / D, the
    # same curve on another scale.
    held, dims = len(world_model.normalizer.constant_state_dims), world_model.meta.state_dim
    assert held >= 24 and dims == 105
    spans, actions = same_inputs(train_windows, task)
    everything, _ = trainer_u(small_step_model(world_model), spans, actions, train_windows.history)
    informative, _ = trainer_u(
        small_step_model(world_model, uncertainty_dims="informative"), spans, actions, train_windows.history
    )
    torch.testing.assert_close(informative * (dims - held) / dims, everything)
    assert (informative[1:] > everything[1:]).all()


def test_per_head_u_is_not_the_shared_input_u(world_model, task, train_windows) -> None:
    """The test above can fail: feeding one state to all heads (the old imagination) gives another u."""
    spans, actions = same_inputs(train_windows, task)
    streams, _ = trainer_u(small_step_model(world_model, feedback="per_head"), spans, actions, train_windows.history)
    shared, _ = trainer_u(small_step_model(world_model, feedback="mean"), spans, actions, train_windows.history)
    torch.testing.assert_close(streams[0], shared[0])  # step 1 is the shared history's prediction in both
    assert not torch.allclose(streams[-1], shared[-1], rtol=1e-2)


def test_reference_is_one_definition_for_every_source(world_model, train_windows, tmp_path):
    """u_ref is the final model's mean u at the step over training windows: a checkpoint's stored record is read,
    else it is measured on the training windows; a calibrated threshold T or validation metrics never enter it."""
    loaded = copy.copy(world_model)
    loaded.path = tmp_path / "checkpoint.pt"
    loaded.path.write_bytes(b"")  # only its folder would be read: metrics.jsonl must not be
    rows = [{"step": 10, "world_model/val_epistemic/step_02": 0.04}]
    (tmp_path / "metrics.jsonl").write_text("".join(json.dumps(row) + "\n" for row in rows))
    loaded.resolved_schedule = {"mode": "adaptive", "threshold": 0.03, "threshold_file": "t.yaml", "anchor": 4}
    record = measure_reference(world_model.model, train_windows)
    for estimator in ("disagreement", "max_std"):
        measured = reference_uncertainty(loaded, estimator, 2, train_windows)
        assert measured.source == "measured_at_load" and measured.split == "train" and measured.forecast_step == 2
        assert measured.value == record["values"][estimator][1] and measured.definition == DEFINITION
    assert reference_uncertainty(loaded, "disagreement", 4, train_windows).value == record["values"]["disagreement"][3]

    loaded.reference = {**record, "values": {"disagreement": [0.5, 0.25], "max_std": [0.7, 0.6]}}
    stored = reference_uncertainty(loaded, "max_std", 2)  # stored: no windows needed
    assert (stored.value, stored.source) == (0.6, "checkpoint") and "z-units" in stored.units
    assert reference_uncertainty(loaded, "disagreement", 4, train_windows).source == "measured_at_load"  # not stored
    with pytest.raises(ConfigError, match="penalty=raw"):
        reference_uncertainty(world_model, "disagreement", 2)  # nothing stored, no windows
    with pytest.raises(ConfigError, match="reference_step"):
        reference_uncertainty(world_model, "disagreement", train_windows.forecast + 1, train_windows)


def test_max_std_is_normalized_by_a_max_std_reference(make_env) -> None:
    env = make_env(uncertainty="max_std", penalty_lambda=1.0)
    reference = env.penalty.reference
    assert reference.estimator == "max_std" and env.describe()["penalty"]["u_ref"] == reference.value
    _, rewards, _, extras = env.step(torch.zeros(8, 8))
    torch.testing.assert_close(extras["raw_reward"] - rewards, extras["uncertainty_per_env"] / reference.value)


def test_bad_penalty_settings_are_refused() -> None:
    with pytest.raises(ConfigError, match="penalty"):
        ImaginationConfig(penalty="scaled")  # type: ignore[arg-type]  # the check under test
    with pytest.raises(ConfigError, match="truncate_kappa"):
        ImaginationConfig(truncate_kappa=0.0)
    with pytest.raises(ConfigError, match="reference_step"):
        ImaginationConfig(reference_step=0)


def test_u_ref_is_recorded_where_lambda_is(make_env, tmp_path: Path) -> None:
    described = make_env(penalty_lambda=0.5).describe()
    assert described["penalty_lambda"] == 0.5 and described["penalty"]["penalty_lambda"] == 0.5
    assert described["penalty"]["formula"] == "lambda * u / u_ref" and described["penalty"]["u_ref_source"]["detail"]
    raw = make_env(penalty="raw").describe()["penalty"]
    assert raw["formula"] == "lambda * u" and raw["u_ref"] is not None  # recorded even where it is not used
