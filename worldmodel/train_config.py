"""The schema of a world-model training run (``mopo train-wm``) and what its truncation section refers to.

:class:`TrainConfig` nests the data, model, truncation, optimizer, loss and logging sections.
:func:`resolve_schedule` fills in what the truncation section points at: the adaptive threshold T from a frozen
thresholds file (anchor@k, or its conformal threshold), or the rollout lengths a scripted run replays from a finished
run's ``metrics.jsonl``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar, Literal

from worldmodel.data import DataConfig
from worldmodel.errors import ConfigError
from worldmodel.horizon import TruncationConfig
from worldmodel.metrics import read_jsonl
from worldmodel.model import ModelConfig
from worldmodel.ranges import bounded, check_ranges
from worldmodel.thresholds import ResolvedThreshold, estimator_key, lookup_conformal_threshold, lookup_threshold


@dataclass
class OptimConfig:
    """Optimizer and minibatching."""

    lr: float = bounded(1e-3, low=0, open_low=True)
    """Adam learning rate."""
    weight_decay: float = bounded(0.0, low=0)
    """Adam weight decay."""
    grad_clip: float = bounded(1.0, low=0)
    """Global gradient-norm clip (finite, >= 0; 0 disables)."""
    batch_size: int = bounded(1024, low=1)
    """Windows per minibatch (B)."""
    minibatches_per_iteration: int = bounded(20, low=1)
    """Minibatches in one training iteration."""

    def __post_init__(self) -> None:
        check_ranges(self, "optim")


@dataclass
class LossConfig:
    """Loss terms; keys of the loss dict match these weights."""

    state: Literal["nll", "beta_nll", "mse"] = "nll"
    """Gaussian negative log-likelihood (true NLL, with the log-std terms), β-NLL (β = 0.5, the NLL weighted by
    the detached variance^β so near-deterministic dims do not starve the others) or mean squared error."""
    termination_weight: float = bounded(1.0, low=0)
    """Weight of the termination head's BCE (when the dataset has termination)."""
    contact_weight: float = bounded(1.0, low=0)
    """Weight of the contact head's BCE (when the dataset has contacts)."""

    def __post_init__(self) -> None:
        check_ranges(self, "loss")


@dataclass
class LogConfig:
    """Validation, logging and checkpoints."""

    eval_interval: int = bounded(1, low=1)
    """Validate every this many iterations (and at the last)."""
    val_windows: int = bounded(1024, low=0)
    """Validation windows evaluated (a fixed subset, the same every time); 0 = all."""
    checkpoint_interval: int = bounded(10, low=1)
    """Write ``checkpoint.pt`` every this many iterations (and at the last)."""
    tensorboard: bool = True
    """Write TensorBoard events beside ``metrics.jsonl``."""


@dataclass
class TrainConfig:
    """A world-model training run: ``mopo train-wm --config configs/ant/wm.yaml --config configs/wm/adaptive.yaml``."""

    RENAMED: ClassVar[dict[str, str]] = {"schedule": "truncation"}
    """Old keys refused with a hint (:func:`worldmodel.config.from_dict`) and mapped in saved configs
    (:func:`worldmodel.config.upgrade`)."""

    data: DataConfig = field(default_factory=DataConfig)
    """Dataset, split, windows and normalization."""
    model: ModelConfig = field(default_factory=ModelConfig)
    """Network and uncertainty estimator."""
    truncation: TruncationConfig = field(default_factory=TruncationConfig)
    """Rollout truncation: warm-up phases and the main phase's mode (fixed, adaptive, scripted, rwmu)."""
    optim: OptimConfig = field(default_factory=OptimConfig)
    """Optimizer and minibatching."""
    loss: LossConfig = field(default_factory=LossConfig)
    """Loss terms."""
    log: LogConfig = field(default_factory=LogConfig)
    """Validation, logging and checkpoints."""
    run_dir: str = "runs/wm"
    """Output folder: checkpoint.pt, metrics.jsonl, TensorBoard events, calibration.json."""
    seed: int = bounded(0, low=0)
    """Seeds every random generator of the run (bootstrap, minibatches, init, dropout)."""
    device: str = "auto"
    """``auto`` (CUDA when present), ``cpu`` or ``cuda[:i]``."""
    torch_threads: int = bounded(0, low=0)
    """CPU threads for torch (``torch.set_num_threads``); 0 keeps torch's default."""

    def __post_init__(self) -> None:
        check_ranges(self)


RESUMABLE_CHANGES = ("run_dir", "device", "log.", "truncation.iterations")
"""Config keys that may differ between a checkpoint and the run resuming it."""


def resolve_schedule(config: TrainConfig) -> tuple[TruncationConfig, ResolvedThreshold | None]:
    """The schedule with what it refers to filled in: the adaptive threshold (a number) and a scripted recording.

    Returns:
        The resolved schedule, and the adaptive threshold with where it came from (None unless ``adaptive``).

    Raises:
        ConfigError: If an adaptive run has no threshold or a scripted run no recording.
    """
    schedule, threshold = config.truncation, None
    if schedule.mode == "adaptive":
        threshold = resolve_threshold(config)
        schedule = dataclasses.replace(schedule, threshold=threshold.value)
    if schedule.mode == "scripted" and not schedule.scripted_lengths:
        if schedule.scripted_from is None:
            raise ConfigError(
                "truncation.mode=scripted needs truncation.scripted_lengths=[...] or "
                "truncation.scripted_from=<run folder>"
            )
        schedule = dataclasses.replace(schedule, scripted_lengths=recorded_lengths(schedule.scripted_from))
    return schedule, threshold


def recorded_lengths(run_dir: str | Path) -> list[int]:
    """Per-iteration executed rollout lengths of a finished run, rounded to whole steps.

    Raises:
        ConfigError: If the run has no ``metrics.jsonl`` with rollout lengths.
    """
    path = Path(run_dir) / "metrics.jsonl"
    if not path.is_file():
        raise ConfigError(f"truncation.scripted_from: {path} does not exist; point it at a finished train-wm run")
    rows = sorted(read_jsonl(path), key=lambda row: row["step"])
    lengths = [max(1, round(row["world_model/rollout_length"])) for row in rows if "world_model/rollout_length" in row]
    if not lengths:
        raise ConfigError(f"truncation.scripted_from: {path} holds no world_model/rollout_length rows")
    return lengths


def resolve_threshold(config: TrainConfig) -> ResolvedThreshold:
    """The adaptive threshold T: ``truncation.threshold`` when it is a number, else the frozen one in
    ``truncation.threshold_file``: anchor@k, or with ``threshold: conformal`` its conformal threshold at ``anchor``
    and ``alpha``.

    The file's entry must come from the task and state layout of ``data.path`` (a warning where only the
    dataset differs; see :func:`~worldmodel.thresholds.check_source`).

    Raises:
        ConfigError: If neither is set, the file lacks this estimator's anchor (or conformal thresholds at this
            alpha), or it was calibrated on another task or state layout.
    """
    schedule = config.truncation
    if schedule.threshold is not None and schedule.threshold != "conformal":
        return ResolvedThreshold(float(schedule.threshold), "given")
    file, estimator, anchor = schedule.threshold_file, estimator_key(config.model), schedule.anchor
    if file is None and schedule.threshold == "conformal":
        raise ConfigError(
            "truncation.threshold=conformal reads T from truncation.threshold_file, which is not set; set it to the "
            f"thresholds YAML written by `mopo calibrate ... alpha={schedule.alpha:g}`"
        )
    if file is None:
        raise ConfigError(
            "truncation.mode=adaptive needs a threshold T: set truncation.threshold=<value> or "
            "truncation.threshold_file=<thresholds.yaml written by mopo calibrate> (with truncation.anchor=k)"
        )
    if schedule.threshold == "conformal":
        return lookup_conformal_threshold(file, estimator, anchor, schedule.alpha, config.data.path)
    return ResolvedThreshold(lookup_threshold(file, estimator, anchor, config.data.path), "anchor", file, anchor)
