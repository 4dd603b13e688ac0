"""anchor@k threshold calibration over several warm-up runs (paper, Sec. "Adaptive Rollout Truncation").

During the full-horizon warm-up iterations each run records the batch-mean epistemic uncertainty at every
forecast step; the run's anchor@k threshold is the median over those iterations of the value at step k
(:meth:`Trainer.calibration`). ``mopo calibrate`` trains ``seeds`` runs through the warm-up only, averages
each anchor's threshold over the runs and writes them into a frozen-thresholds YAML (the paper's Table of
frozen thresholds is the pattern), keyed by estimator, so adaptive configs can refer to it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from worldmodel.config import load_config, to_dict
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
        the runs' folders and provenance.
    """
    per_run: list[dict[str, float]] = []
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
        trainer.resume_if_possible()
        trainer.fit()
        thresholds = trainer.calibration()
        missing = [k for k in config.anchors if f"anchor@{k}" not in thresholds]
        if missing:
            raise ConfigError(f"calibrate: anchors {missing} exceed the warm-up horizon {len(thresholds)}")
        per_run.append({f"anchor@{k}": thresholds[f"anchor@{k}"] for k in config.anchors})
        runs.append(str(run_dir))
    assert train_config is not None and trainer is not None
    averaged = {key: float(np.mean([run[key] for run in per_run])) for key in per_run[0]}
    entry = {
        "thresholds": averaged,
        "source": dataset_source(trainer.dataset),
        "per_run": per_run,
        "runs": runs,
        "warmup": [train_config.truncation.warmup_single_iterations, train_config.truncation.warmup_full_iterations],
        "calibrate_config": to_dict(config),
        "versions": versions(),
    }
    write_thresholds(config.output, estimator_key(train_config.model), entry)
    return entry
