"""World-model training with warm-up phases and adaptive rollout truncation (paper, Sec. Method).

One *iteration* is ``optim.minibatches_per_iteration`` minibatches of training windows. The phase of an
iteration comes from :class:`~worldmodel.horizon.TrainingSchedule`:

- ``warmup_single``: single-step prediction; each head is trained on its own bootstrap sample of the
  training windows (Sec. "Warm-Up Strategy"). The bootstrap is drawn once per run as a count of how
  often each window occurs in each head's sample, shape (E, num_windows), and enters the loss as a
  per-(head, window) weight, so all heads still share one backbone pass.
- ``warmup_full``: full-horizon rollouts; the batch-mean epistemic uncertainty at every forecast step is
  recorded, so the anchor@k threshold is the median over these iterations of the value at step k.
- ``main``: the configured rollout horizon (fixed, adaptive truncation, a scripted replay, or RWM-U's
  full horizon from the start).

Every iteration logs losses, executed rollout length, cumulative rollout steps (the paper's compute
proxy: one per executed forecast step per iteration, averaged over the iteration's minibatches), training
FLOPs (analytic, GRU-inclusive, history included; see :mod:`worldmodel.flops`), validation RMSE per
forecast step, uncertainty per step and wall time. Checkpoints are self-contained and resume exactly.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Literal

import numpy as np
import torch

from worldmodel import distributed
from worldmodel.checkpoint import CHECKPOINT_FORMAT, check_checkpoint_fits, load_checkpoint
from worldmodel.config import ConfigError, changed_keys, to_dict
from worldmodel.data import DataConfig, WindowData, load_splits
from worldmodel.errors import NonFiniteTrainingError, name_some, nonfinite_parameters
from worldmodel.evaluate import chunked, rollout_errors, subset
from worldmodel.flops import training_flops
from worldmodel.horizon import HorizonSchedule, TrainingSchedule, TruncationConfig
from worldmodel.io import (
    atomic_torch_save,
    atomic_write_json,
    provenance,
    resolve_device,
    seed_everything,
)
from worldmodel.lock import FolderLock
from worldmodel.metrics import MetricLogger, drop_rows_after, read_jsonl
from worldmodel.minibatch import Minibatch, draw_minibatch
from worldmodel.model import ModelConfig, Prediction, WorldModel
from worldmodel.rollout import autoregressive_rollout
from worldmodel.thresholds import estimator_key, lookup_threshold


@dataclass
class OptimConfig:
    """Optimizer and minibatching."""

    lr: float = 1e-3
    """Adam learning rate."""
    weight_decay: float = 0.0
    """Adam weight decay."""
    grad_clip: float = 1.0
    """Global gradient-norm clip (finite, >= 0; 0 disables)."""
    batch_size: int = 1024
    """Windows per minibatch (B)."""
    minibatches_per_iteration: int = 20
    """Minibatches in one training iteration."""

    def __post_init__(self) -> None:
        for name in ("batch_size", "minibatches_per_iteration"):
            if getattr(self, name) < 1:
                raise ConfigError(f"optim.{name} must be >= 1, got {getattr(self, name)}")
        limits = {"lr": self.lr > 0, "weight_decay": self.weight_decay >= 0, "grad_clip": self.grad_clip >= 0}
        for name, ok in limits.items():
            value = getattr(self, name)
            if not (ok and math.isfinite(value)):
                bound = "> 0" if name == "lr" else ">= 0"
                raise ConfigError(f"optim.{name} must be a finite number {bound}, got {value}; fix the config")


@dataclass
class LossConfig:
    """Loss terms; keys of the loss dict match these weights."""

    state: Literal["nll", "beta_nll", "mse"] = "nll"
    """Gaussian negative log-likelihood (true NLL, with the log-std terms), β-NLL (β = 0.5, the NLL weighted by
    the detached variance^β so near-deterministic dims do not starve the others) or mean squared error."""
    termination_weight: float = 1.0
    """Weight of the termination head's BCE (when the dataset has termination)."""
    contact_weight: float = 1.0
    """Weight of the contact head's BCE (when the dataset has contacts)."""

    def __post_init__(self) -> None:
        for name in ("termination_weight", "contact_weight"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"loss.{name} must be a finite number >= 0, got {value}; fix the config")


@dataclass
class LogConfig:
    """Validation, logging and checkpoints."""

    eval_interval: int = 1
    """Validate every this many iterations (and at the last)."""
    val_windows: int = 1024
    """Validation windows evaluated (a fixed subset, the same every time); 0 = all."""
    checkpoint_interval: int = 10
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
    seed: int = 0
    """Seeds every random generator of the run (bootstrap, minibatches, init, dropout)."""
    device: str = "auto"
    """``auto`` (CUDA when present), ``cpu`` or ``cuda[:i]``."""
    torch_threads: int = 0
    """CPU threads for torch (``torch.set_num_threads``); 0 keeps torch's default."""

    def __post_init__(self) -> None:
        if self.torch_threads < 0:
            raise ConfigError(f"torch_threads must be >= 0 (0 = torch default), got {self.torch_threads}")


RESUMABLE_CHANGES = ("run_dir", "device", "log.", "truncation.iterations")
"""Config keys that may differ between a checkpoint and the run resuming it."""

ProgressCallback = Callable[[dict[str, Any]], None]


class Trainer:
    """Trains a :class:`WorldModel` from a config; resumable from its checkpoint.

    Args:
        config: The run config.
        progress: Optional callback receiving each iteration's summary (the CLI draws a progress bar); called on
            rank 0 only when ``torchrun`` runs several processes.

    Under ``torchrun`` the processes train one model on the split global minibatch (:mod:`worldmodel.distributed`);
    rank 0 alone validates and writes the checkpoint, metrics, TensorBoard events and calibration.

    Raises:
        ConfigError: If the global minibatch has fewer rows than there are processes.
    """

    def __init__(self, config: TrainConfig, progress: ProgressCallback | None = None) -> None:
        self.config = config
        if config.torch_threads > 0:
            torch.set_num_threads(config.torch_threads)
        self.device = distributed.local_device(resolve_device(config.device))
        distributed.init(self.device)
        self.progress = progress if distributed.is_main() else None
        if config.optim.batch_size < distributed.world_size():
            raise ConfigError(
                f"optim.batch_size={config.optim.batch_size} is split across {distributed.world_size()} processes; "
                "raise it to at least the number of processes"
            )
        self.generator = seed_everything(config.seed)
        self.dataset, self.normalizer, self.train_windows, self.val_windows = load_splits(config.data, self.device)
        meta = self.dataset.meta
        self.model = WorldModel(
            config.model, meta.state_dim, meta.action_dim, meta.contact_dim, meta.has_termination
        ).to(self.device)
        self.model.fix_dims(self.normalizer.constant_state_dims)
        self.informative_dims = ~self.model.fixed_dims
        distributed.decorrelate_rng(config.seed, 0)
        self.optimizer = torch.optim.Adam(
            self.model.parameters(), lr=config.optim.lr, weight_decay=config.optim.weight_decay
        )
        self.schedule = TrainingSchedule(resolve_schedule(config), config.data.forecast, estimator_key(config.model))
        self.bootstrap_counts = self._draw_bootstrap()
        self.val_ids = subset(self.val_windows.num_windows, config.log.val_windows, config.seed + 1)
        self.iteration = 0
        self.cumulative_rollout_steps = 0.0
        self.cumulative_flops = 0.0
        self.elapsed_seconds = 0.0
        self.warmup_uncertainty: list[list[float]] = []
        self.rollout_lengths: list[float] = []
        self.run_dir = Path(config.run_dir)
        self._run_dir_lock = contextlib.ExitStack()
        self._holds_run_dir = False

    # ----------------------------------------------------------------------------------------------------
    # setup

    def _draw_bootstrap(self) -> torch.Tensor:
        """Per-head bootstrap counts over training windows, shape (E, num_windows), drawn from the seed."""
        rng = np.random.default_rng(self.config.seed)
        num_windows = self.train_windows.num_windows
        members = self.model.num_members
        counts = np.stack(
            [np.bincount(rng.integers(0, num_windows, num_windows), minlength=num_windows) for _ in range(members)]
        )
        return torch.as_tensor(counts, dtype=torch.float32, device=self.device)

    # ----------------------------------------------------------------------------------------------------
    # one iteration

    def _minibatch_loss(
        self, windows: WindowData, minibatch: Minibatch, schedule: HorizonSchedule, record: bool
    ) -> tuple[dict[str, torch.Tensor], int, list[float]]:
        batch = windows.batch(minibatch.ids)
        terms: dict[str, list[torch.Tensor]] = {}

        def on_step(step: int, prediction: Prediction, target_row: int) -> None:
            losses = minibatch.step_losses(prediction, batch, target_row, self.config.loss.state, self.informative_dims)
            for name, value in losses.items():
                terms.setdefault(name, []).append(value)

        stats = autoregressive_rollout(
            self.model,
            batch.states,
            batch.actions,
            self.config.data.history,
            schedule.max_steps,
            schedule=schedule,
            on_step=on_step,
            record_uncertainty=record,
            reduce_batch_mean=minibatch.global_mean,
        )
        losses = {name: torch.stack(values).mean() for name, values in terms.items()}
        return losses, stats.executed_steps, stats.batch_uncertainty

    def _loss_weight(self, name: str) -> float:
        return {
            "state": 1.0,
            "termination": self.config.loss.termination_weight,
            "contacts": self.config.loss.contact_weight,
        }[name]

    def train_iteration(self) -> dict[str, float]:
        """Runs one iteration (minibatches, then validation when due) and returns its metrics."""
        start = time.perf_counter()
        plan = self.schedule.plan(self.iteration)
        horizon = plan.horizon
        record = horizon.needs_uncertainty or plan.phase == "warmup_full"
        self.model.train()
        executed, loss_sums = [], {}
        step_uncertainty = np.zeros(self.config.data.forecast)
        step_counts = np.zeros(self.config.data.forecast)
        history = self.config.data.history
        batch_size = self.config.optim.batch_size
        flops = 0.0
        counts = self.bootstrap_counts if plan.bootstrap else None
        first_nonfinite: torch.Tensor | None = None
        for index in range(self.config.optim.minibatches_per_iteration):
            minibatch = draw_minibatch(self.generator, self.train_windows.num_windows, batch_size, counts)
            losses, steps, uncertainty = self._minibatch_loss(self.train_windows, minibatch, horizon, record)
            weighted = torch.stack([self._loss_weight(name) * value for name, value in losses.items()])
            first_nonfinite = _mark_nonfinite(first_nonfinite, weighted.detach(), index)
            total = weighted.sum()
            self.optimizer.zero_grad(set_to_none=True)
            total.backward()
            distributed.all_reduce_gradients(self.model.parameters())  # each shard's loss is its part of the sum
            if self.config.optim.grad_clip > 0:
                torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.config.optim.grad_clip)
            self.optimizer.step()
            executed.append(steps)
            for name, value in losses.items():
                loss_sums[name] = loss_sums.get(name, 0.0) + value.detach()  # summed on the device, read once
            step_uncertainty[: len(uncertainty)] += uncertainty
            step_counts[: len(uncertainty)] += 1
            flops += training_flops(self.model, batch_size, history, steps)
        count = len(executed)
        rollout_length = float(np.mean(executed))
        self.rollout_lengths.append(rollout_length)
        self.cumulative_rollout_steps += rollout_length
        self.cumulative_flops += flops
        mean_uncertainty = np.divide(
            step_uncertainty, step_counts, out=np.full_like(step_uncertainty, np.nan), where=step_counts > 0
        )
        if plan.phase == "warmup_full":
            self.warmup_uncertainty.append(mean_uncertainty.tolist())
        self.iteration += 1
        summed = distributed.all_reduce_sum(torch.stack(list(loss_sums.values()))).tolist()  # adds the shards' parts
        assert first_nonfinite is not None  # minibatches_per_iteration >= 1
        self._check_finite(dict(zip(loss_sums, summed, strict=True)), first_nonfinite)
        metrics = {f"world_model/loss_{name}": value / count for name, value in zip(loss_sums, summed, strict=True)}
        metrics.update(
            {
                "world_model/rollout_length": rollout_length,
                "world_model/cumulative_rollout_steps": self.cumulative_rollout_steps,
                "world_model/cumulative_flops": self.cumulative_flops,
                "world_model/phase": float(plan.phase_index),
            }
        )
        for step in range(len(mean_uncertainty)):
            if step_counts[step] > 0:
                metrics[f"world_model/train_epistemic/step_{step + 1:02d}"] = mean_uncertainty[step]
        last = self.iteration == self.schedule.total_iterations
        if self.iteration % self.config.log.eval_interval == 0 or last:
            metrics.update(distributed.run_on_main(self.validate))
        self.elapsed_seconds += time.perf_counter() - start
        metrics["world_model/wall_time_s"] = self.elapsed_seconds
        return metrics

    def _check_finite(self, loss_sums: dict[str, float], first_nonfinite: torch.Tensor) -> None:
        """Stops the run before anything of this iteration is logged or saved when a weighted loss term or a
        parameter is NaN or infinite.

        Args:
            loss_sums: Each term's unweighted loss summed over the iteration (all processes).
            first_nonfinite: Per term (same order), the first minibatch (this process) at which its weighted value
                was non-finite, -1 where never. Shape: (K,) int64.

        Raises:
            NonFiniteTrainingError: Naming the iteration, the terms (earliest first) and the parameters.
        """
        weights = {name: self._loss_weight(name) for name in loss_sums}
        bad_terms = [name for name, value in loss_sums.items() if not math.isfinite(weights[name] * value)]
        bad_params = nonfinite_parameters(self.model)
        if not bad_terms and not bad_params:
            return
        first = dict(zip(loss_sums, first_nonfinite.tolist(), strict=True))
        minibatches = self.config.optim.minibatches_per_iteration
        bad_terms.sort(key=lambda name: first[name] if first[name] >= 0 else minibatches)
        described = []
        for name in bad_terms:
            text = f"world_model/loss_{name}"
            if not math.isfinite(weights[name]):
                text += f" (weight {weights[name]})"
            if first[name] >= 0:
                text += f" from minibatch {first[name] + 1} of {minibatches}"
            described.append(text)
        found = [f"non-finite {', '.join(described)}"] if described else []
        if bad_params:
            found.append(f"non-finite parameters {name_some(bad_params)}")
        raise NonFiniteTrainingError(
            f"world-model training diverged at iteration {self.iteration}: {'; '.join(found)}; nothing of it was "
            f"written and {self._last_checkpoint_text()}; lower optim.lr or check optim.weight_decay, "
            "optim.grad_clip and the loss weights, then train into a new run_dir"
        )

    def _last_checkpoint_text(self) -> str:
        path = self.run_dir / "checkpoint.pt"
        return f"the last good checkpoint {path} is kept" if path.exists() else f"{path} was never written"

    def validate(self) -> dict[str, float]:
        """Validation RMSE (normalized units) and uncertainty per forecast step, full horizon, no truncation."""
        history, horizon = self.config.data.history, self.config.data.forecast
        batches = (self.val_windows.batch(ids) for ids in chunked(self.val_ids, self.config.optim.batch_size))
        # Validation draws (dropout masks, random-head feedback) must not move the training RNG stream, or a
        # run resumed with another log.eval_interval would no longer continue as if never stopped.
        devices = [self.device] if self.device.type == "cuda" else []
        with torch.random.fork_rng(devices=devices):
            errors = rollout_errors(self.model, batches, history, horizon, self.dataset.meta.layout)
        metrics = {
            "world_model/val_rmse_mean": float(errors.rmse.mean()),
            "world_model/val_rmse_last": float(errors.rmse[-1]),
            "world_model/val_epistemic_mean": float(errors.epistemic.mean()),
        }
        for step in range(horizon):
            metrics[f"world_model/val_rmse/step_{step + 1:02d}"] = float(errors.rmse[step])
            metrics[f"world_model/val_epistemic/step_{step + 1:02d}"] = float(errors.epistemic[step])
            metrics[f"world_model/val_aleatoric/step_{step + 1:02d}"] = float(errors.aleatoric[step])
        return metrics

    # ----------------------------------------------------------------------------------------------------
    # the run

    def fit(self) -> dict[str, float]:
        """Trains until the schedule's last iteration, resuming where a checkpoint left off.

        The run folder is locked for the whole run (:class:`~worldmodel.lock.FolderLock`), and ``metrics.jsonl``
        first loses its rows past the current iteration (all of them on a fresh start): rows that a run killed
        after its last checkpoint logged are recomputed, never duplicated.

        Raises:
            FolderLockedError: If another process trains into the same run folder.
            NonFiniteTrainingError: If a loss or the parameters become non-finite (the last checkpoint is kept).
        """
        main = distributed.is_main()
        self._hold_run_dir()
        try:
            if main:
                drop_rows_after(self.run_dir / "metrics.jsonl", self.iteration)
            metrics = self._train_to_end()
            if main:
                self.write_calibration()
        finally:
            self._release_run_dir()
        return metrics

    def _train_to_end(self) -> dict[str, float]:
        main = distributed.is_main()
        metrics: dict[str, float] = {}
        total = self.schedule.total_iterations
        tensorboard = self.config.log.tensorboard
        # Other ranks log to no writer: rank 0 alone writes the run folder.
        logger = MetricLogger.to_folder(self.run_dir, tensorboard=tensorboard) if main else MetricLogger([])
        with logger:
            while self.iteration < total:
                metrics = self.train_iteration()
                logger.log(self.iteration, metrics)
                due = self.iteration % self.config.log.checkpoint_interval == 0 or self.iteration == total
                if due and main:
                    self.save_checkpoint(self.run_dir / "checkpoint.pt")
                if self.progress is not None:
                    self.progress(
                        {
                            "iteration": self.iteration,
                            "total": total,
                            "phase": self.schedule.plan(self.iteration - 1).phase,
                            **metrics,
                        }
                    )
        return metrics

    def _hold_run_dir(self) -> None:
        """Locks the run folder (rank 0) until :meth:`_release_run_dir`; a second call while held does nothing."""
        if distributed.is_main() and not self._holds_run_dir:
            self._run_dir_lock.enter_context(FolderLock(self.run_dir, "train-wm"))
            self._holds_run_dir = True

    def _release_run_dir(self) -> None:
        self._run_dir_lock.close()
        self._holds_run_dir = False

    def calibration(self) -> dict[str, float]:
        """anchor@k thresholds: median over the full-horizon warm-up iterations of the uncertainty at step k."""
        if not self.warmup_uncertainty:
            return {}
        table = np.asarray(self.warmup_uncertainty)
        return {f"anchor@{k}": float(np.median(table[:, k - 1])) for k in range(1, table.shape[1] + 1)}

    def write_calibration(self) -> None:
        """Writes ``run_dir/calibration.json`` (anchor@k thresholds of this run) when a full warm-up was seen."""
        thresholds = self.calibration()
        if thresholds:
            atomic_write_json(
                self.run_dir / "calibration.json",
                {
                    "estimator": self.schedule.estimator_key,
                    "iterations": len(self.warmup_uncertainty),
                    "thresholds": thresholds,
                    "provenance": provenance(to_dict(self.config), self.config.seed),
                },
            )

    # ----------------------------------------------------------------------------------------------------
    # checkpoints

    def state_dict(self) -> dict[str, Any]:
        return {
            "format": CHECKPOINT_FORMAT,
            "config": to_dict(self.config),
            "model_config": to_dict(self.config.model),
            "model": self.model.state_dict(),
            "normalizer": self.normalizer.state_dict(),
            "data_counts": {"segments": self.dataset.num_segments, "rows": self.dataset.num_rows},
            "resolved_schedule": to_dict(self.schedule.config),
            "dataset_meta": dataclasses.asdict(self.dataset.meta),
            "iteration": self.iteration,
            "optimizer": self.optimizer.state_dict(),
            "rng": {
                "generator": self.generator.get_state(),
                "torch": torch.get_rng_state(),
                "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else None,
            },
            "counters": {
                "cumulative_rollout_steps": self.cumulative_rollout_steps,
                "cumulative_flops": self.cumulative_flops,
                "elapsed_seconds": self.elapsed_seconds,
            },
            "warmup_uncertainty": self.warmup_uncertainty,
            "rollout_lengths": self.rollout_lengths,
            "provenance": provenance(to_dict(self.config), self.config.seed),
        }

    def save_checkpoint(self, path: str | Path) -> Path:
        """Writes the checkpoint atomically.

        Raises:
            NonFiniteTrainingError: If a parameter is NaN or infinite (nothing is written).
        """
        bad = nonfinite_parameters(self.model)
        if bad:
            raise NonFiniteTrainingError(
                f"{path} not written: the world model's parameters {name_some(bad)} are not finite at iteration "
                f"{self.iteration}; lower optim.lr or check optim.weight_decay and the loss weights"
            )
        return atomic_torch_save(path, self.state_dict())

    def resume_if_possible(self) -> bool:
        """Continues from ``run_dir/checkpoint.pt`` when it exists; returns whether it did.

        Where the run folder moved, the device changed, logging changed or ``truncation.iterations`` grew,
        training resumes; any other change to the config is refused. The run folder stays locked from here to
        the end of :meth:`fit`.

        Raises:
            ConfigError: If the checkpoint was written for other data or by a different config (keys named).
            FolderLockedError: If another process trains into the same run folder.
        """
        self._hold_run_dir()
        try:
            return self._resume_from_checkpoint()
        except BaseException:
            self._release_run_dir()
            raise

    def _resume_from_checkpoint(self) -> bool:
        path = self.run_dir / "checkpoint.pt"
        if not path.exists():
            return False
        state = load_checkpoint(path, self.device)
        check_checkpoint_fits(state, self.dataset.meta, str(path))
        changed = changed_keys(state["config"], to_dict(self.config), RESUMABLE_CHANGES)
        if changed:
            raise ConfigError(
                f"{path} was written with a different config (changed: {changed}); "
                "use a new run_dir or the same config to resume"
            )
        counts = {"segments": self.dataset.num_segments, "rows": self.dataset.num_rows}
        if state["data_counts"] != counts:
            raise ConfigError(
                f"{path} was trained on {state['data_counts']} of {self.config.data.path} but it now holds {counts}; "
                "the split and normalization would change, so start a new run_dir"
            )
        resolved = changed_keys(state["resolved_schedule"], to_dict(self.schedule.config), ("iterations",))
        if resolved:
            raise ConfigError(
                f"{path}: the schedule it trained with differs in {resolved} (e.g. an edited threshold_file); "
                "restore it or start a new run_dir"
            )
        self.load_state_dict(state, str(path))
        return True

    def load_state_dict(self, state: dict[str, Any], where: str = "checkpoint") -> None:
        """Restores a checkpoint written by :meth:`save_checkpoint` for this run's dataset and model."""
        check_checkpoint_fits(state, self.dataset.meta, where)
        self.model.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.iteration = int(state["iteration"])
        self.generator.set_state(state["rng"]["generator"])
        torch.set_rng_state(state["rng"]["torch"])
        if state["rng"]["cuda"] is not None and torch.cuda.is_available():
            torch.cuda.set_rng_state_all(state["rng"]["cuda"])
        distributed.decorrelate_rng(self.config.seed, self.iteration)
        counters = state["counters"]
        self.cumulative_rollout_steps = counters["cumulative_rollout_steps"]
        self.cumulative_flops = counters["cumulative_flops"]
        self.elapsed_seconds = counters["elapsed_seconds"]
        self.warmup_uncertainty = [list(row) for row in state["warmup_uncertainty"]]
        self.rollout_lengths = list(state["rollout_lengths"])


def _mark_nonfinite(first: torch.Tensor | None, weighted: torch.Tensor, index: int) -> torch.Tensor:
    """Per loss term, the first minibatch index with a non-finite weighted value, -1 where none yet (on the
    device: no host synchronisation per minibatch). Shapes: ``first`` (K,) int64 or None, ``weighted`` (K,)."""
    if first is None:
        first = torch.full(weighted.shape, -1, dtype=torch.long, device=weighted.device)
    return torch.where(~torch.isfinite(weighted) & (first < 0), index, first)


def resolve_schedule(config: TrainConfig) -> TruncationConfig:
    """The schedule with what it refers to filled in: the adaptive threshold and a scripted recording.

    Raises:
        ConfigError: If an adaptive run has no threshold or a scripted run no recording.
    """
    schedule = config.truncation
    if schedule.mode == "adaptive" and schedule.threshold is None:
        schedule = dataclasses.replace(schedule, threshold=resolve_threshold(config))
    if schedule.mode == "scripted" and not schedule.scripted_lengths:
        if schedule.scripted_from is None:
            raise ConfigError(
                "truncation.mode=scripted needs truncation.scripted_lengths=[...] or "
                "truncation.scripted_from=<run folder>"
            )
        schedule = dataclasses.replace(schedule, scripted_lengths=recorded_lengths(schedule.scripted_from))
    return schedule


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


def resolve_threshold(config: TrainConfig) -> float:
    """The adaptive threshold T: ``truncation.threshold``, else the frozen one in ``truncation.threshold_file``.

    The file's entry must come from the task and state layout of ``data.path`` (a warning where only the
    dataset differs; see :func:`~worldmodel.thresholds.check_source`).

    Raises:
        ConfigError: If neither is set, the file lacks this estimator's anchor, or it was calibrated on another
            task or state layout.
    """
    schedule = config.truncation
    if schedule.threshold is not None:
        return schedule.threshold
    if schedule.threshold_file is None:
        raise ConfigError(
            "truncation.mode=adaptive needs a threshold T: set truncation.threshold=<value> or "
            "truncation.threshold_file=<thresholds.yaml written by mopo calibrate> (with truncation.anchor=k)"
        )
    return lookup_threshold(schedule.threshold_file, estimator_key(config.model), schedule.anchor, config.data.path)
