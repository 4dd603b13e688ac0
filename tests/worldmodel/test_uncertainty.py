from __future__ import annotations

import math

import torch

from worldmodel.model import Prediction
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
