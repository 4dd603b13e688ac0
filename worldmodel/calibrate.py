"""anchor@k threshold calibration over several warm-up runs (paper, Sec. "Adaptive Rollout Truncation").

During the full-horizon warm-up iterations each run records the batch-mean epistemic uncertainty at every
forecast step; the run's anchor@k threshold is the median over those iterations of the value at step k
(:meth:`Trainer.calibration`). ``mopo calibrate`` trains ``seeds`` runs through the warm-up only, averages
each anchor's threshold over the runs and writes them into a frozen-thresholds YAML (the paper's Table of
frozen thresholds is the pattern), keyed by estimator, so adaptive configs can refer to it.

With ``alpha`` it also writes conformal thresholds (:mod:`worldmodel.conformal`): after each warm-up, the model rolls
out over the validation windows, split by segment into a calibration and a check half; per anchor k, T is the
ceil((n+1)(1-alpha))-th smallest step-k u of the calibration halves (pooled over the runs), and its empirical
coverage on the check halves is reported beside the anchor@k thresholds' own coverage there.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from worldmodel.config import load_config, to_dict
from worldmodel.conformal import HeldOut, anchor_step_uncertainty, conformal_entry, conformal_rank, held_out_split
from worldmodel.errors import ConfigError
from worldmodel.io import versions
from worldmodel.ranges import bounded, check_ranges
from worldmodel.thresholds import dataset_source, estimator_key, write_thresholds
from worldmodel.train_config import TrainConfig
from worldmodel.trainer import Trainer


@dataclass
class CalibrateConfig:
    """``mopo calibrate --config configs/ant/calibrate.yaml --config configs/ant/calibrate_quick.yaml``."""

    train_config: str | list[str] = ""
    """The ``train-wm`` YAML, or the YAMLs stacked in order, whose model, data and warm-up lengths are calibrated
    (its main phase is skipped)."""
    train_overrides: list[str] = field(default_factory=list)
    """``key=value`` overrides applied to that config."""
    seeds: int = bounded(3, low=1)
    """Independent warm-up runs (seeds 0 .. seeds-1); the paper averages over at least 3."""
    anchors: list[int] = bounded([2, 4, 6, 8], low=1, nonempty=True)
    """Forecast steps k whose thresholds are written as ``anchor@k``."""
    alpha: float | None = bounded(None, 0, 1, open_low=True, open_high=True, none=True)
    """Also write the conformal thresholds at this miscoverage (``truncation.threshold: conformal`` reads them), with
    their empirical coverage on held-out validation windows; null: anchor@k only."""
    output: str = "configs/ant/thresholds.yaml"
    """Frozen-thresholds YAML; other estimators' entries already in it are kept."""
    run_dir: str = "runs/calibrate"
    """Folder for the warm-up runs (one sub-folder per seed)."""

    def __post_init__(self) -> None:
        check_ranges(self)
        if not self.train_config:
            raise ConfigError(
                "calibrate: train_config is empty; pass the train-wm YAMLs to stack, e.g. "
                "[configs/ant/wm.yaml, configs/wm/fixed32.yaml]"
            )


def calibrate(config: CalibrateConfig, progress: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Runs the warm-ups, averages the thresholds and writes them into ``config.output``.

    Returns:
        The entry written: thresholds per anchor, their source (task, state layout, dataset), per-run values,
        the runs' folders and provenance; with ``alpha``, the conformal thresholds and their coverage.

    Raises:
        ConfigError: If the config has no full-horizon warm-up, an anchor exceeds its horizon, or (with ``alpha``)
            a run's held-out calibration windows are too few for alpha (before any training).
    """
    per_run: list[dict[str, float]] = []
    held_out: list[HeldOut] = []
    runs = []
    train_config, trainer = None, None
    for seed in range(config.seeds):
        run_dir = Path(config.run_dir) / f"seed_{seed}"
        overrides = [*config.train_overrides, f"seed={seed}", f"run_dir={run_dir}"]
        train_config = load_config(TrainConfig, config.train_config, overrides)
        schedule = train_config.truncation
        warmup = schedule.warmup_single_iterations + schedule.warmup_full_iterations
        if schedule.mode == "rwmu" or schedule.warmup_full_iterations == 0:
            raise ConfigError(
                f"calibrate: {config.train_config} has no full-horizon warm-up (mode={schedule.mode}, "
                f"warmup_full_iterations={schedule.warmup_full_iterations}); anchor@k is measured there"
            )
        overrides += [f"truncation.iterations={warmup}", "truncation.mode=fixed"]
        train_config = load_config(TrainConfig, config.train_config, overrides)
        trainer = Trainer(train_config, progress=progress)
        if config.alpha is not None:
            split = held_out_split(trainer.val_windows, train_config.data.split_seed)
            conformal_rank(split[0].size, config.alpha)  # too few held-out rollouts: refused before training
        trainer.resume_if_possible()
        trainer.fit()
        thresholds = trainer.calibration()
        missing = [k for k in config.anchors if f"anchor@{k}" not in thresholds]
        if missing:
            raise ConfigError(f"calibrate: anchors {missing} exceed the warm-up horizon {len(thresholds)}")
        per_run.append({f"anchor@{k}": thresholds[f"anchor@{k}"] for k in config.anchors})
        runs.append(str(run_dir))
        if config.alpha is not None:  # the model at the end of its warm-up on both held-out halves
            batch_size = train_config.optim.batch_size
            calibration, check = (
                anchor_step_uncertainty(trainer.model, trainer.val_windows, ids, config.anchors, batch_size)
                for ids in split
            )
            held_out.append((calibration, check))
    assert train_config is not None and trainer is not None
    averaged = {key: float(np.mean([run[key] for run in per_run])) for key in per_run[0]}
    conformal = {} if config.alpha is None else {"conformal": conformal_entry(held_out, averaged, config.alpha)}
    entry = {
        "thresholds": averaged,
        **conformal,
        "source": dataset_source(trainer.dataset),
        "per_run": per_run,
        "runs": runs,
        "warmup": [train_config.truncation.warmup_single_iterations, train_config.truncation.warmup_full_iterations],
        "calibrate_config": to_dict(config),
        "versions": versions(),
    }
    write_thresholds(config.output, estimator_key(train_config.model), entry)
    return entry
