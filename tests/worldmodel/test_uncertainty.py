from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from tests.worldmodel.test_trainer import tiny_config, write_linear_dataset
from worldmodel.dataset import TrajectoryDataset
from worldmodel.dataset_writer import DatasetWriter
from worldmodel.errors import ConfigError
from worldmodel.model import ModelConfig, Prediction, WorldModel
from worldmodel.trainer import Trainer
from worldmodel.uncertainty import aleatoric, batch_uncertainty, epistemic, max_predicted_std


def _prediction() -> Prediction:
    # E=2 members, B=2, D=2: means chosen by hand
    mean = torch.tensor([[[0.0, 0.0], [1.0, 1.0]], [[2.0, 0.0], [1.0, 1.0]]])
    log_std = torch.log(torch.tensor([[[1.0, 2.0], [1.0, 1.0]], [[3.0, 0.0 + 1.0], [1.0, 1.0]]]))
    return Prediction(mean, log_std)


def test_epistemic_is_population_variance_mean_over_dims() -> None:
    u = epistemic(_prediction())
    # sample 0: dim 0 values {0, 2} -> population variance 1; dim 1 {0, 0} -> 0; mean over dims 0.5
    torch.testing.assert_close(u, torch.tensor([0.5, 0.0]))
    assert u.shape == (2,)


def test_aleatoric_is_mean_predicted_variance() -> None:
    torch.testing.assert_close(aleatoric(_prediction()), torch.tensor([(1 + 4 + 9 + 1) / 4, 1.0]))


def test_batch_uncertainty_is_batch_mean() -> None:
    value = batch_uncertainty(epistemic(_prediction()))
    assert value.dim() == 0 and math.isclose(value.item(), 0.25)


def test_max_predicted_std_is_max_over_members_of_norm() -> None:
    expected = torch.tensor([max(math.sqrt(1 + 4), math.sqrt(9 + 1)), math.sqrt(2)])
    torch.testing.assert_close(max_predicted_std(_prediction()), expected)


def test_identical_members_have_zero_epistemic() -> None:
    mean = torch.randn(1, 3, 4).expand(5, 3, 4)
    # Zero up to float rounding of the member mean (5 identical float32 values).
    torch.testing.assert_close(epistemic(Prediction(mean, torch.zeros(5, 3, 4))), torch.zeros(3), rtol=0, atol=1e-12)


def _with_held_dim() -> Prediction:
    """E=2, B=2, D=3: the first two dims of :func:`_prediction`, and a third that both members predict as 0 (a dim
    held constant, as Ant-v5's always-zero contact forces)."""
    base = _prediction()
    zeros = torch.zeros(2, 2, 1)
    return Prediction(torch.cat([base.mean, zeros], dim=-1), torch.cat([base.log_std, zeros - 10.0], dim=-1))


def test_informative_dims_leave_the_held_dims_out_of_u() -> None:
    prediction, informative = _with_held_dim(), torch.tensor([True, True, False])
    torch.testing.assert_close(epistemic(prediction, informative), torch.tensor([0.5, 0.0]))  # as without the dim
    torch.testing.assert_close(epistemic(prediction), torch.tensor([0.5, 0.0]) * 2 / 3)  # all D: diluted by 2/3
    expected = torch.tensor([max(math.sqrt(1 + 4), math.sqrt(9 + 1)), math.sqrt(2)])
    torch.testing.assert_close(max_predicted_std(prediction, informative), expected)


def test_the_model_names_its_uncertainty_dims() -> None:
    for setting, expected in (("all", None), ("informative", [True, False, True, True])):
        config = ModelConfig(hidden_size=4, num_layers=1, num_heads=2, head_hidden=[4], uncertainty_dims=setting)
        model = WorldModel(config, 4, 1)
        model.fix_dims([1])
        dims = model.uncertainty_dims
        assert (dims is None) if expected is None else dims.tolist() == expected
    with pytest.raises(ConfigError, match=r"uncertainty_dims: expected one of \('all', 'informative'\), got 'some'"):
        ModelConfig(uncertainty_dims="some")  # type: ignore[arg-type]  # the wrong value is the test


def test_informative_u_makes_the_same_truncation_decisions_on_its_own_scale(tmp_path: Path) -> None:
    """On a layout with an always-zero dim (as Ant-v5's contact forces), u over the informative dims is u over all D
    times D / I: the warm-up's u and the anchor@k threshold scale alike, and an adaptive run truncates alike."""
    linear = TrajectoryDataset.open(write_linear_dataset(tmp_path / "linear", segments=16))
    padded = tmp_path / "padded"
    meta = dataclasses.replace(linear.meta, state_dim=5, layout={**linear.meta.layout, "always_zero": (4, 5)})
    with DatasetWriter(padded, meta) as writer:
        for i in range(linear.num_segments):
            rows = linear.segment(i)
            states = np.concatenate([rows["states"], np.zeros((len(rows["states"]), 1))], axis=1)
            writer.append_segment(states, rows["actions"], terminated=rows["terminated"])
    runs = {}
    for setting in ("all", "informative"):
        overrides = ["data.constant_dims=passthrough", f"model.uncertainty_dims={setting}"]
        warmup = Trainer(tiny_config(padded, tmp_path / f"fixed_{setting}", *overrides))
        warmup.fit()
        assert warmup.model.fixed_dims.tolist() == [False] * 4 + [True]
        threshold = warmup.calibration()["anchor@2"]
        adaptive = Trainer(
            tiny_config(
                padded, tmp_path / setting, *overrides, "truncation.mode=adaptive", f"truncation.threshold={threshold}"
            )
        )
        adaptive.fit()
        runs[setting] = (np.array(warmup.warmup_uncertainty), threshold, adaptive.rollout_lengths)
    (u_all, t_all, lengths_all), (u_informative, t_informative, lengths_informative) = runs["all"], runs["informative"]
    np.testing.assert_allclose(u_informative * 4 / 5, u_all, rtol=1e-5)  # the zero dim diluted u by 4 / 5
    assert t_informative * 4 / 5 == pytest.approx(t_all, rel=1e-5)
    assert lengths_informative == lengths_all
    assert any(length < 32 for length in lengths_all[5:])  # it did truncate (18 steps here), so the test has teeth
