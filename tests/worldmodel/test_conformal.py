"""The conformal threshold: its rank by hand, its coverage on synthetic exchangeable u, too few rollouts refused, the
held-out split, and the way from ``mopo calibrate ... alpha=`` through the thresholds file to a checkpoint."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from tests.worldmodel.test_trainer import TINY, write_linear_dataset
from worldmodel.calibrate import CalibrateConfig, calibrate
from worldmodel.checkpoint import load_world_model
from worldmodel.config import load_config
from worldmodel.conformal import (
    anchor_step_uncertainty,
    conformal_rank,
    conformal_threshold,
    coverage,
    held_out_split,
    minimum_scores,
)
from worldmodel.errors import ConfigError
from worldmodel.reference import reference_uncertainty
from worldmodel.rollout import autoregressive_rollout
from worldmodel.thresholds import lookup_conformal_threshold
from worldmodel.train_config import TrainConfig
from worldmodel.trainer import Trainer

ALPHA = 0.2
"""The tests' miscoverage: not the default 0.1, so that a lost alpha shows."""
WINDOWS = ["data.stride=8"]
"""9 windows per 128-row segment: 4 validation segments of 16 give 18 calibration and 18 check windows."""


@pytest.mark.parametrize(
    ("n", "alpha", "rank"), [(9, 0.1, 9), (10, 0.1, 10), (99, 0.1, 90), (19, 0.2, 16), (4, 0.2, 4)]
)
def test_rank_is_the_ceiling_of_n_plus_one_times_one_minus_alpha(n: int, alpha: float, rank: int) -> None:
    # (9+1)*0.9 = 9; (10+1)*0.9 = 9.9 -> 10; (99+1)*0.9 = 90 exactly (in floats 90.00000000000001, not 91);
    # (19+1)*0.8 = 16; (4+1)*0.8 = 4.
    assert conformal_rank(n, alpha) == rank


def test_the_threshold_is_that_order_statistic() -> None:
    scores = np.random.default_rng(0).permutation(np.arange(1.0, 11.0))  # 1 .. 10 shuffled
    assert conformal_threshold(scores, 0.1).value == 10.0  # rank ceil(11 * 0.9) = 10
    threshold = conformal_threshold(scores, ALPHA)  # rank ceil(11 * 0.8) = 9
    assert (threshold.value, threshold.rank, threshold.n, threshold.alpha) == (9.0, 9, 10, ALPHA)
    assert coverage(scores, threshold.value) == 0.9


@pytest.mark.parametrize("alpha", [0.1, 0.05, 0.3])
def test_too_few_rollouts_for_alpha_are_refused_in_one_line(alpha: float) -> None:
    least = minimum_scores(alpha)  # 9, 19, 3
    assert conformal_rank(least, alpha) == least
    with pytest.raises(ConfigError, match=rf"{least - 1} held-out rollouts are too few for alpha={alpha:g}") as error:
        conformal_threshold(np.ones(least - 1), alpha)
    assert f"n >= {least}" in str(error.value) and "\n" not in str(error.value)


TRIALS = 20_000
SLACK = 5 * math.sqrt(0.1 * 0.9 / TRIALS)
"""Each trial draws n calibration scores and one new score; whether the new one is covered is a Bernoulli draw with
p = r / (n + 1) for continuous exchangeable u, independent across trials, so the covered count is Binomial(TRIALS, p).
With p >= 1 - alpha = 0.9 the fraction falls more than 5 binomial standard deviations (0.0106) below 0.9 with
probability < 3e-7: a failure is a broken rank, not bad luck. The same bound fails the uncorrected quantile below."""


def _trials(draw: str, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(TRIALS, n) calibration scores and (TRIALS,) new scores: i.i.d. log-normal u, or exchangeable but dependent
    (every trial's scores share a random scale, as one model's u shares its level)."""
    scores = rng.lognormal(-4.0, 1.0, (TRIALS, n + 1))
    if draw == "shared_scale":
        scores *= rng.lognormal(0.0, 2.0, (TRIALS, 1))
    return scores[:, :n], scores[:, n]


@pytest.mark.parametrize("draw", ["iid", "shared_scale"])
def test_coverage_on_synthetic_exchangeable_u_meets_one_minus_alpha(draw: str) -> None:
    alpha, n = 0.1, 10  # few rollouts, where the finite-sample correction decides: r = 10 of 10, not 9
    calibration, new = _trials(draw, n, np.random.default_rng(1))
    thresholds = np.array([conformal_threshold(row, alpha).value for row in calibration])
    covered = float(np.mean(new <= thresholds))
    assert 1 - alpha - SLACK <= covered <= 10 / 11 + SLACK  # r / (n + 1) = 10 / 11 = 0.909 exactly, in expectation
    uncorrected = np.quantile(calibration, 1 - alpha, axis=1, method="inverted_cdf")  # rank ceil(n (1 - alpha)) = 9
    assert float(np.mean(new <= uncorrected)) < 1 - alpha - SLACK  # 9 / 11 = 0.818: the test tells them apart


def test_pooled_runs_cover_a_rollout_of_a_run_drawn_at_random() -> None:
    # calibrate pools equal numbers of held-out u from each run; runs whose u lie on scales 10x apart still give a
    # T that covers a new rollout of one of them, drawn at random, at >= 1 - alpha (module docstring: measured, not
    # proven; the same binomial bound).
    alpha, runs, per_run = 0.1, 3, 4
    rng = np.random.default_rng(2)
    scales = np.array([1.0, 3.0, 10.0])
    pooled = (rng.random((TRIALS, runs, per_run)) * scales[:, None]).reshape(TRIALS, -1)
    new = rng.random(TRIALS) * scales[rng.integers(0, runs, TRIALS)]
    thresholds = np.array([conformal_threshold(row, alpha).value for row in pooled])
    assert float(np.mean(new <= thresholds)) >= 1 - alpha - SLACK


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_linear_dataset(tmp_path_factory.mktemp("data") / "linear", segments=16)


@pytest.fixture(scope="module")
def calibrated(data: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    """Two tiny warm-up runs calibrated at alpha = 0.2: the thresholds file and the entry written."""
    folder = tmp_path_factory.mktemp("calibrate")
    train_yaml = folder / "train.yaml"
    train_yaml.write_text("truncation:\n  mode: adaptive\n")
    config = CalibrateConfig(
        train_config=str(train_yaml),
        train_overrides=[f"data.path={data}", *TINY, *WINDOWS],
        seeds=2,
        anchors=[2, 4],
        alpha=ALPHA,
        output=str(folder / "thresholds.yaml"),
        run_dir=str(folder / "runs"),
    )
    return folder / "thresholds.yaml", calibrate(config)


def conformal_config(data: Path, run_dir: Path, thresholds: Path, *overrides: str) -> TrainConfig:
    return load_config(
        TrainConfig,
        None,
        [
            f"data.path={data}",
            f"run_dir={run_dir}",
            *TINY,
            *WINDOWS,
            "truncation.mode=adaptive",
            "truncation.threshold=conformal",
            f"truncation.alpha={ALPHA}",
            f"truncation.threshold_file={thresholds}",
            *overrides,
        ],
    )


def test_held_out_halves_share_no_segment(data: Path, tmp_path: Path) -> None:
    windows = Trainer(
        conformal_config(data, tmp_path / "run", Path("unused.yaml"), "truncation.mode=fixed")
    ).val_windows
    calibration, check = held_out_split(windows, seed=0)
    assert np.array_equal(np.sort(np.concatenate([calibration, check])), np.arange(windows.num_windows))
    segment_of = np.searchsorted(windows.dataset.segment_starts, windows.starts, side="right") - 1
    assert set(segment_of[calibration]).isdisjoint(segment_of[check])
    assert (calibration.size, check.size) == (18, 18)
    one_segment = Trainer(
        conformal_config(data, tmp_path / "one", Path("unused.yaml"), "truncation.mode=fixed", "data.val_fraction=0.05")
    ).val_windows
    with pytest.raises(ConfigError, match=r"from 1 segment\(s\).*raise data.val_fraction"):
        held_out_split(one_segment, seed=0)


def test_held_out_u_is_the_u_truncation_tests(data: Path, tmp_path: Path) -> None:
    # The scores are the per-window u whose batch mean the rollout hands the stop rule, at the same step.
    trainer = Trainer(conformal_config(data, tmp_path / "run", Path("unused.yaml"), "truncation.mode=fixed"))
    ids = np.arange(12)
    scores = anchor_step_uncertainty(trainer.model, trainer.val_windows, ids, [2, 4], batch_size=5)
    batch, history = trainer.val_windows.batch(ids), trainer.config.data.history
    trainer.model.eval()
    with torch.no_grad():
        stats = autoregressive_rollout(trainer.model, batch.states, batch.actions, history, 4, record_uncertainty=True)
    assert scores[2].shape == (12,)
    assert scores[2].mean() == pytest.approx(stats.batch_uncertainty[1], rel=1e-5)
    assert scores[4].mean() == pytest.approx(stats.batch_uncertainty[3], rel=1e-5)


def test_calibrate_writes_conformal_thresholds_with_alpha_n_and_coverage(calibrated: tuple[Path, dict]) -> None:
    path, entry = calibrated
    conformal = yaml.safe_load(path.read_text())["ensemble"]["conformal"]
    assert conformal == entry["conformal"]
    assert (conformal["alpha"], conformal["n"], conformal["check_windows"]) == (ALPHA, 2 * 18, 2 * 18)
    assert set(conformal["thresholds"]) == set(conformal["coverage"]) == set(conformal["anchor_coverage"])
    assert set(conformal["thresholds"]) == {"anchor@2", "anchor@4"}
    assert all(0 <= value <= 1 for value in [*conformal["coverage"].values(), *conformal["anchor_coverage"].values()])
    assert [run["n"] for run in conformal["per_run"]] == [18, 18]
    assert conformal["thresholds"]["anchor@2"] > 0


def test_a_conformal_run_trains_with_that_threshold_and_records_it(
    data: Path, calibrated: tuple[Path, dict], tmp_path: Path
) -> None:
    path, entry = calibrated
    expected = entry["conformal"]
    resolved = lookup_conformal_threshold(path, "ensemble", 2, ALPHA, data)
    assert (resolved.value, resolved.alpha, resolved.n) == (expected["thresholds"]["anchor@2"], ALPHA, 36)
    assert resolved.coverage == expected["coverage"]["anchor@2"] and resolved.rule == "conformal"
    trainer = Trainer(conformal_config(data, tmp_path / "run", path))
    assert trainer.schedule.config.threshold == resolved.value != entry["thresholds"]["anchor@2"]
    trainer.fit()
    loaded = load_world_model(tmp_path / "run")
    assert loaded.threshold == resolved.to_dict()  # the checkpoint keeps T with its alpha and n
    assert loaded.resolved_schedule["threshold"] == resolved.value
    assert reference_uncertainty(loaded).source == "checkpoint"  # u_ref is the trained model's own, not T
    assert Trainer(conformal_config(data, tmp_path / "run", path)).resume_if_possible()


def test_conformal_settings_are_checked_in_one_line(data: Path, calibrated: tuple[Path, dict], tmp_path: Path) -> None:
    path, _ = calibrated
    refusals = [
        (("truncation.alpha=0.1",), r"at alpha=0.2 but truncation.alpha=0.1; set truncation.alpha=0.2 or recalibrate"),
        (("truncation.anchor=6",), r"conformal has no anchor@6 \(has \['anchor@2', 'anchor@4'\]\)"),
        (("truncation.threshold_file=null",), r"threshold=conformal reads T from truncation.threshold_file"),
    ]
    for overrides, message in refusals:
        with pytest.raises(ConfigError, match=message) as error:
            Trainer(conformal_config(data, tmp_path / "run", path, *overrides))
        assert "\n" not in str(error.value)
    for overrides, message in (
        (("truncation.threshold=conformally",), r"truncation.threshold: 'conformally' fits none of"),
        (("truncation.alpha=1",), r"truncation.alpha must be a finite number in \(0, 1\), got 1"),
        (
            ("truncation.threshold=-1",),
            r"truncation.threshold must be a finite number >= 0, 'conformal' or null, got -1",
        ),
    ):
        with pytest.raises(ConfigError, match=message):
            conformal_config(data, tmp_path / "run", path, *overrides)


def test_a_file_without_conformal_thresholds_says_how_to_write_them(data: Path, calibrated: tuple[Path, dict]) -> None:
    path, _ = calibrated
    table = yaml.safe_load(path.read_text())
    del table["ensemble"]["conformal"]
    anchors_only = path.parent / "anchors_only.yaml"
    anchors_only.write_text(yaml.safe_dump(table))
    with pytest.raises(
        ConfigError, match=r"has no conformal thresholds; write them with `mopo calibrate .* alpha=0.2`"
    ):
        lookup_conformal_threshold(anchors_only, "ensemble", 2, ALPHA, data)


def test_calibrate_refuses_too_few_held_out_rollouts_before_training(data: Path, tmp_path: Path) -> None:
    train_yaml = tmp_path / "train.yaml"
    train_yaml.write_text("truncation:\n  mode: adaptive\n")
    config = CalibrateConfig(
        train_config=str(train_yaml),
        train_overrides=[f"data.path={data}", *TINY, *WINDOWS],
        seeds=1,
        anchors=[2],
        alpha=0.01,  # needs 99 held-out rollouts; the calibration half has 18
        output=str(tmp_path / "thresholds.yaml"),
        run_dir=str(tmp_path / "runs"),
    )
    with pytest.raises(ConfigError, match=r"18 held-out rollouts are too few for alpha=0.01 .*n >= 99"):
        calibrate(config)
    assert not (tmp_path / "runs" / "seed_0" / "checkpoint.pt").exists()
