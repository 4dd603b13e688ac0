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

Parts: the schema (:mod:`worldmodel.train_config`), an iteration's sums (:mod:`worldmodel.tally`) and their
divergence check (:mod:`worldmodel.divergence`), validation (:mod:`worldmodel.validation`), exact resume
(:mod:`worldmodel.resume`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from worldmodel import distributed
from worldmodel.checkpoint import CHECKPOINT_FORMAT, check_checkpoint_fits, load_checkpoint
from worldmodel.config import to_dict
from worldmodel.data import load_splits
from worldmodel.divergence import check_finite
from worldmodel.errors import ConfigError, NonFiniteTrainingError, name_some, nonfinite_parameters
from worldmodel.evaluate import subset
from worldmodel.flops import training_flops
from worldmodel.horizon import IterationPlan, TrainingSchedule
from worldmodel.io import atomic_torch_save, atomic_write_json, provenance, resolve_device, seed_everything
from worldmodel.lock import FolderLock
from worldmodel.metrics import MetricLogger, drop_rows_after
from worldmodel.minibatch import bootstrap_counts, draw_minibatch, minibatch_loss
from worldmodel.model import WorldModel
from worldmodel.reference import measure_reference
from worldmodel.resume import check_resumable, data_counts, restore_rng, rng_state
from worldmodel.tally import IterationTally
from worldmodel.thresholds import estimator_key
from worldmodel.train_config import TrainConfig, resolve_schedule
from worldmodel.validation import validation_metrics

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
        resolved, self.threshold = resolve_schedule(config)
        self.schedule = TrainingSchedule(resolved, config.data.forecast, estimator_key(config.model))
        self.bootstrap_counts = bootstrap_counts(
            self.config.seed, self.model.num_members, self.train_windows.num_windows, self.device
        )
        self.val_ids = subset(self.val_windows.num_windows, config.log.val_windows, config.seed + 1)
        self.iteration = 0
        self.cumulative_rollout_steps = 0.0
        self.cumulative_flops = 0.0
        self.elapsed_seconds = 0.0
        self.warmup_uncertainty: list[list[float]] = []
        self.reference: dict[str, Any] | None = None
        """u_ref of the final model (:meth:`measure_reference`), set when training ends; None before."""
        self.rollout_lengths: list[float] = []
        self.run_dir = Path(config.run_dir)
        self._run_dir_lock = contextlib.ExitStack()
        self._holds_run_dir = False

    # ----------------------------------------------------------------------------------------------------
    # setup

    # ----------------------------------------------------------------------------------------------------
    # one iteration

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
        tally = self._train_minibatches(plan)
        metrics = self._close_iteration(plan, tally)
        last = self.iteration == self.schedule.total_iterations
        if self.iteration % self.config.log.eval_interval == 0 or last:
            metrics.update(distributed.run_on_main(self.validate))
        self.elapsed_seconds += time.perf_counter() - start
        metrics["world_model/wall_time_s"] = self.elapsed_seconds
        return metrics

    def _train_minibatches(self, plan: IterationPlan) -> IterationTally:
        """One optimizer step per minibatch of the iteration; returns what they add up to."""
        horizon = plan.horizon
        record = horizon.needs_uncertainty or plan.phase == "warmup_full"
        self.model.train()
        history, batch_size = self.config.data.history, self.config.optim.batch_size
        counts = self.bootstrap_counts if plan.bootstrap else None
        tally = IterationTally(self.config.data.forecast)
        for _ in range(self.config.optim.minibatches_per_iteration):
            minibatch = draw_minibatch(self.generator, self.train_windows.num_windows, batch_size, counts)
            losses, steps, uncertainty = minibatch_loss(
                self.model, self.train_windows, minibatch, horizon, self.config, self.informative_dims, record
            )
            weighted = torch.stack([self._loss_weight(name) * value for name, value in losses.items()])
            self._optimizer_step(weighted.sum())
            flops = training_flops(self.model, batch_size, history, steps)
            tally.add(losses, weighted.detach(), steps, uncertainty, flops)
        return tally

    def _optimizer_step(self, total: torch.Tensor) -> None:
        """Backward pass of the minibatch's weighted loss, gradients summed over processes, clip, Adam step."""
        self.optimizer.zero_grad(set_to_none=True)
        total.backward()
        distributed.all_reduce_gradients(self.model.parameters())  # each shard's loss is its part of the sum
        if self.config.optim.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.config.optim.grad_clip)
        self.optimizer.step()

    def _close_iteration(self, plan: IterationPlan, tally: IterationTally) -> dict[str, float]:
        """Advances the counters and the iteration, stops a diverged run, and returns the training metrics.

        Raises:
            NonFiniteTrainingError: If a weighted loss term or a parameter is NaN or infinite.
        """
        rollout_length = tally.rollout_length
        self.rollout_lengths.append(rollout_length)
        self.cumulative_rollout_steps += rollout_length
        self.cumulative_flops += tally.flops
        mean_uncertainty = tally.mean_uncertainty()
        if plan.phase == "warmup_full":
            self.warmup_uncertainty.append(mean_uncertainty.tolist())
        self.iteration += 1
        summed = distributed.all_reduce_sum(torch.stack(list(tally.loss_sums.values())))  # adds the shards' parts
        loss_sums = dict(zip(tally.loss_sums, summed.tolist(), strict=True))
        assert tally.first_nonfinite is not None  # minibatches_per_iteration >= 1
        weights = {name: self._loss_weight(name) for name in loss_sums}
        minibatches, checkpoint = self.config.optim.minibatches_per_iteration, self.run_dir / "checkpoint.pt"
        check_finite(self.model, self.iteration, loss_sums, weights, tally.first_nonfinite, minibatches, checkpoint)
        metrics = {f"world_model/loss_{name}": value / len(tally.executed) for name, value in loss_sums.items()}
        metrics.update(
            {
                "world_model/rollout_length": rollout_length,
                "world_model/cumulative_rollout_steps": self.cumulative_rollout_steps,
                "world_model/cumulative_flops": self.cumulative_flops,
                "world_model/phase": float(plan.phase_index),
            }
        )
        for step in range(len(mean_uncertainty)):
            if tally.step_counts[step] > 0:
                metrics[f"world_model/train_epistemic/step_{step + 1:02d}"] = mean_uncertainty[step]
        return metrics

    def validate(self) -> dict[str, float]:
        """Validation RMSE (normalized units) and uncertainty per forecast step, full horizon, no truncation."""
        data, batch_size, layout = self.config.data, self.config.optim.batch_size, self.dataset.meta.layout
        return validation_metrics(self.model, self.val_windows, self.val_ids, data, batch_size, layout, self.device)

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
                    if self.iteration == total:
                        self.reference = self.measure_reference()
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

    def measure_reference(self) -> dict[str, Any]:
        """u_ref of the final model on the training windows (:func:`worldmodel.reference.measure_reference`), stored
        in the checkpoint so that every lambda trained on this model is scaled by it."""
        self.model.eval()
        return measure_reference(self.model, self.train_windows)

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
        """The checkpoint: model, optimizer, RNG states and counters, with the config and data it needs."""
        return {
            "format": CHECKPOINT_FORMAT,
            "config": to_dict(self.config),
            "model_config": to_dict(self.config.model),
            "model": self.model.state_dict(),
            "normalizer": self.normalizer.state_dict(),
            "data_counts": data_counts(self.dataset),
            "resolved_schedule": to_dict(self.schedule.config),
            "threshold": None if self.threshold is None else self.threshold.to_dict(),
            "dataset_meta": dataclasses.asdict(self.dataset.meta),
            "iteration": self.iteration,
            "optimizer": self.optimizer.state_dict(),
            "rng": rng_state(self.generator),
            "counters": {
                "cumulative_rollout_steps": self.cumulative_rollout_steps,
                "cumulative_flops": self.cumulative_flops,
                "elapsed_seconds": self.elapsed_seconds,
            },
            "warmup_uncertainty": self.warmup_uncertainty,
            "reference_uncertainty": self.reference,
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
        check_resumable(state, path, self.config, self.dataset, self.schedule.config)
        self.load_state_dict(state, str(path))
        return True

    def load_state_dict(self, state: dict[str, Any], where: str = "checkpoint") -> None:
        """Restores a checkpoint written by :meth:`save_checkpoint` for this run's dataset and model."""
        check_checkpoint_fits(state, self.dataset.meta, where)
        self.model.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.iteration = int(state["iteration"])
        restore_rng(state["rng"], self.generator)
        distributed.decorrelate_rng(self.config.seed, self.iteration)
        counters = state["counters"]
        self.cumulative_rollout_steps = counters["cumulative_rollout_steps"]
        self.cumulative_flops = counters["cumulative_flops"]
        self.elapsed_seconds = counters["elapsed_seconds"]
        self.warmup_uncertainty = [list(row) for row in state["warmup_uncertainty"]]
        self.rollout_lengths = list(state["rollout_lengths"])
        self.reference = state.get("reference_uncertainty")
