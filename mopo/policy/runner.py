"""MopoRunner: rsl-rl's ``OnPolicyRunner`` with the per-iteration hooks MOPO-PPO needs, by subclassing only.

:meth:`MopoRunner.train` runs rsl-rl's own ``learn`` once, for all remaining iterations, and after every PPO
iteration (``done`` = iterations done, 1-based):

1. writes one row at step ``done`` through our :class:`~worldmodel.base.metrics.MetricLogger`: the rollout's metrics
   (:attr:`RunnerHooks.rollout_metrics`, e.g. ``imagination/``) and ``policy/``: ``loss_<name>`` (PPO's mean
   losses), ``learning_rate`` (after the update's adaptation), ``action_std``, ``collection_time_s``,
   ``update_time_s``, ``wall_time_s`` and ``explained_variance`` (of the critic on the rollout's return targets);
   the row also goes to :attr:`RunnerHooks.progress`;
2. every :attr:`RunnerHooks.eval_interval` iterations and after the last: :attr:`RunnerHooks.evaluate` (e.g. the
   simulator evaluation), whose metrics are logged at the same step, then a checkpoint with
   :attr:`RunnerHooks.resume_state` in its ``infos``.

Where the hooks sit: rsl-rl 5.x's learn loop calls nothing of ours per iteration except the algorithm, whose class
the train config names (``algorithm.class_name``). :class:`MopoPPO` therefore times the rollout (first ``act`` to
``compute_returns``, rsl-rl's own split) and the update (``compute_returns`` to the end of ``update``) and hands
an :class:`UpdateRecord` to its listeners at the end of ``update``. 6.x's ``iteration_callbacks`` are called at the
same point (right after ``update``) but do not exist in 5.x; the algorithm serves both majors with one code path.
After every update the losses and the actor's and critic's parameters are checked: a NaN or an infinity stops the
run with :class:`~worldmodel.base.errors.NonFiniteTrainingError` (iteration and term named) before that iteration is
logged, evaluated or checkpointed, so the last checkpoint on disk is the last good one; :meth:`MopoRunner.save`
refuses non-finite parameters too. The checkpoint's ``iter`` is written so that rsl-rl's ``load`` resumes at the
right index on either major (:func:`~mopo.policy.rsl_compat.checkpoint_iteration`); nothing else differs.
:meth:`MopoRunner.load` reads the file weights-only (:mod:`worldmodel.base.safe_load`) and hands the dict to rsl-rl's
own restore steps (:meth:`MopoRunner.restore`), so no file given to this runner runs code.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from rsl_rl.algorithms import PPO
from rsl_rl.runners import OnPolicyRunner
from tensordict import TensorDict
from torch.utils.tensorboard import SummaryWriter

from mopo.policy.rsl_compat import checkpoint_iteration, update_losses
from worldmodel.base.errors import NonFiniteTrainingError, name_some, nonfinite_parameters
from worldmodel.base.io import atomic_write
from worldmodel.base.metrics import MetricLogger
from worldmodel.base.safe_load import load_weights_only

MOPO_PPO = f"{__name__}:MopoPPO"
"""``algorithm.class_name`` that :class:`MopoRunner` needs in its train config."""


@dataclass(frozen=True)
class UpdateRecord:
    """One PPO iteration as the algorithm saw it."""

    losses: dict[str, float]
    """Mean losses of the update (``value``, ``surrogate``, ``entropy``, ...)."""
    learning_rate: float
    """The learning rate after the update (the adaptive schedule changes it)."""
    collection_time_s: float
    """Seconds from the rollout's first ``act`` to ``compute_returns``."""
    update_time_s: float
    """Seconds from ``compute_returns`` to the end of ``update``."""
    explained_variance: float
    """``1 - Var(returns - values) / Var(returns)`` over the rollout, before the update: how much of the GAE return
    targets the critic already predicted (1 perfect, 0 no better than their mean, below 0 worse); NaN when the
    returns do not vary."""


class MopoPPO(PPO):
    """rsl-rl's PPO, unchanged, that also times each iteration and reports it to ``update_listeners``."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.update_listeners: list[Callable[[UpdateRecord], None]] = []
        """Called after every ``update`` with its :class:`UpdateRecord`."""
        self._rollout_start: float | None = None
        self._collection_end = 0.0
        self._explained_variance = math.nan

    def act(self, obs: TensorDict) -> torch.Tensor:
        if self._rollout_start is None:
            self._rollout_start = time.perf_counter()
        return super().act(obs)

    def compute_returns(self, obs: TensorDict) -> None:
        self._collection_end = time.perf_counter()
        super().compute_returns(obs)
        returns, values = self.storage.returns, self.storage.values
        spread = returns.var()
        self._explained_variance = float(1 - (returns - values).var() / spread) if spread > 0 else math.nan

    def update(self) -> Any:
        result = super().update()
        end = time.perf_counter()
        start = self._rollout_start if self._rollout_start is not None else self._collection_end
        record = UpdateRecord(
            losses=update_losses(result),
            learning_rate=float(self.learning_rate),
            collection_time_s=self._collection_end - start,
            update_time_s=end - self._collection_end,
            explained_variance=self._explained_variance,
        )
        self._rollout_start = None
        for listener in self.update_listeners:
            listener(record)
        return result


Evaluate = Callable[[OnPolicyRunner, int], dict[str, float]]
"""``evaluate(runner, iterations_done) -> metrics`` (namespaced keys, e.g. ``sim/return``)."""


@dataclass
class RunnerHooks:
    """What :meth:`MopoRunner.train` does besides PPO (module docstring)."""

    logger: MetricLogger
    """Writes every row, at step = PPO iterations done."""
    rollout_metrics: Callable[[], dict[str, float]] = dict
    """Metrics of the rollout just collected, called once per iteration after the update."""
    evaluate: Evaluate | None = None
    """Called every ``eval_interval`` iterations and after the last; None skips the evaluations."""
    eval_interval: int = 1
    """K: iterations between evaluations and checkpoints, counted from where :meth:`MopoRunner.train` starts (a
    resumed run evaluates K, 2K, ... iterations after its checkpoint)."""
    checkpoint: Path | None = None
    """Where the runner checkpoint is written (atomically) after each evaluation point; None writes none."""
    checkpoint_infos: dict[str, Any] = field(default_factory=dict)
    """Extra ``infos`` of every checkpoint, beside ``completed_iterations``."""
    resume_state: Callable[[], dict[str, Any]] | None = None
    """What a checkpoint carries beside PPO's own state so that a resumed run continues exactly (the imagined envs,
    the generators); called at every checkpoint, stored in its ``infos`` as ``resume``."""
    progress: Callable[[dict[str, Any]], None] | None = None
    """Called with ``iteration``, ``total`` and each logged row."""


@dataclass
class TrainingSummary:
    """What :meth:`MopoRunner.train` returns."""

    iterations: int
    """PPO iterations done in total (resumed ones included)."""
    last_iteration: dict[str, float] = field(default_factory=dict)
    """The last per-iteration row (rollout metrics and ``policy/``)."""
    last_evaluation: dict[str, float] = field(default_factory=dict)
    """The last evaluation's metrics (empty without evaluations)."""


class MopoRunner(OnPolicyRunner):
    """``OnPolicyRunner`` whose :meth:`train` runs ``learn`` with the hooks of :class:`RunnerHooks`.

    Args:
        env: The vectorized env (rsl-rl ``VecEnv``).
        train_cfg: rsl-rl's train config; its ``algorithm.class_name`` must be :data:`MOPO_PPO`.
        log_dir: rsl-rl's own log folder (TensorBoard, ``model_<it>.pt``); None writes nothing there.
        device: Torch device of the networks.

    Raises:
        ValueError: If the config's algorithm is not :class:`MopoPPO`.
    """

    alg: MopoPPO

    def __init__(self, env: Any, train_cfg: dict, log_dir: str | None = None, device: str = "cpu") -> None:
        super().__init__(env, train_cfg, log_dir=log_dir, device=device)
        if not isinstance(self.alg, MopoPPO):
            raise ValueError(
                f"MopoRunner: algorithm.class_name is {train_cfg['algorithm']['class_name']!r}; "
                f"pass runner_config(config, algorithm=MOPO_PPO)"
            )
        self.iterations_done = 0
        """PPO iterations done, resumed ones included (rsl-rl's iteration index counts differently per major)."""
        self._hooks: RunnerHooks | None = None
        self._summary = TrainingSummary(0)
        self._start = 0.0
        self._first = 0
        self._total = 0
        self.alg.update_listeners.append(self._end_iteration)

    def load(
        self, path: str, load_cfg: dict | None = None, strict: bool = True, map_location: str | None = None
    ) -> dict:
        """rsl-rl's ``load`` with the file read as tensors and plain data only (:func:`load_weights_only`; rsl-rl
        reads it with ``weights_only=False``, which runs whatever the file holds), then :meth:`restore`.

        Raises:
            UnsafeFileError: If the file refers to code or objects other than tensors and plain data.
            ConfigError: If it cannot be read.
        """
        loaded = load_weights_only(path, "policy checkpoint", "mopo train-policy", map_location)
        return self.restore(loaded, load_cfg, strict)

    def restore(self, loaded: dict[str, Any], load_cfg: dict | None = None, strict: bool = True) -> dict:
        """What rsl-rl's ``load`` (the same in 5.0 to 6.x) does with the dict it read: the algorithm's models and
        states (``load_cfg`` picks which, None all), the iteration index where ``load_cfg`` asks for it; returns the
        checkpoint's ``infos``."""
        if self.alg.load(loaded, load_cfg, strict):
            self.current_learning_iteration = loaded["iter"]
        return loaded["infos"]

    def resume(self, loaded: dict[str, Any]) -> dict[str, Any]:
        """Restores a checkpoint written by :meth:`train`, read with :func:`load_weights_only` (weights, optimizer,
        iteration, :attr:`iterations_done`); returns its ``infos``."""
        infos = self.restore(loaded)
        self.iterations_done = int(infos["completed_iterations"])
        return infos

    def save(self, path: str, infos: dict | None = None) -> None:
        """rsl-rl's ``save`` with ``iter`` such that ``load`` resumes after :attr:`iterations_done` on any major.

        Raises:
            NonFiniteTrainingError: If a parameter is NaN or infinite (nothing is written).
        """
        self.require_finite(f"{path} not written")
        saved = self.alg.save()
        saved["iter"] = checkpoint_iteration(self.iterations_done)
        saved["infos"] = infos
        torch.save(saved, path)
        self.logger.save_model(path, self.iterations_done)

    def train(self, total_iterations: int, hooks: RunnerHooks, init_at_random_ep_len: bool = False) -> TrainingSummary:
        """Runs PPO until ``total_iterations`` are done, calling ``hooks`` (module docstring).

        Args:
            total_iterations: Iterations in total; a resumed runner runs only the missing ones.
            hooks: Logger, evaluation, checkpoint and progress hooks.
            init_at_random_ep_len: rsl-rl's option: start the episodes at random time steps.

        Returns:
            Iterations done and the last rows logged.
        """
        self._hooks, self._total, self._start = hooks, total_iterations, time.perf_counter()
        self._first = self.iterations_done
        self._summary = TrainingSummary(self.iterations_done)
        try:
            if total_iterations > self.iterations_done:
                self.learn(total_iterations - self.iterations_done, init_at_random_ep_len=init_at_random_ep_len)
        except RuntimeError as error:  # e.g. torch's Normal refusing a NaN std while acting
            if isinstance(error, NonFiniteTrainingError) or not self.nonfinite_parameters():
                raise
            self._diverged(self.iterations_done + 1, [], f" ({error})")
        finally:
            self._hooks = None
            writer = getattr(self.logger, "writer", None)  # 5.0 creates the attribute in learn() only
            if isinstance(writer, SummaryWriter):
                writer.close()  # rsl-rl stops only its own LogWriter subclasses, not TensorBoard's
        return self._summary

    def nonfinite_parameters(self) -> list[str]:
        """Names (``actor.``/``critic.`` prefixed) of the PPO parameters that hold a NaN or an infinity."""
        return [f"actor.{name}" for name in nonfinite_parameters(self.alg.actor)] + [
            f"critic.{name}" for name in nonfinite_parameters(self.alg.critic)
        ]

    def require_finite(self, what: str) -> None:
        """Raises NonFiniteTrainingError (message starting with ``what``) when a PPO parameter is NaN or infinite."""
        bad = self.nonfinite_parameters()
        if bad:
            raise NonFiniteTrainingError(
                f"{what}: the policy's parameters {name_some(bad)} are not finite after {self.iterations_done} PPO "
                "iterations; lower ppo.learning_rate or check the PPO config"
            )

    def _check_finite(self, record: UpdateRecord) -> None:
        """Raises NonFiniteTrainingError naming the iteration, the losses and parameters that are NaN or infinite."""
        bad_losses = [f"policy/loss_{name}" for name, value in record.losses.items() if not math.isfinite(value)]
        if bad_losses or self.nonfinite_parameters():
            self._diverged(self.iterations_done + 1, bad_losses)

    def _diverged(self, iteration: int, bad_losses: list[str], detail: str = "") -> None:
        bad_params = self.nonfinite_parameters()
        found = [f"non-finite {', '.join(bad_losses)}"] if bad_losses else []
        if bad_params:
            found.append(f"non-finite parameters {name_some(bad_params)}")
        checkpoint = self._hooks.checkpoint if self._hooks is not None else None
        kept = (
            f"the last good checkpoint {checkpoint} is kept" if checkpoint and checkpoint.exists() else "no checkpoint"
        )
        raise NonFiniteTrainingError(
            f"PPO diverged at iteration {iteration}: {'; '.join(found)}{detail}; nothing of it was written "
            f"({kept}); lower ppo.learning_rate or check the PPO config and the imagination's rewards"
        )

    def _end_iteration(self, record: UpdateRecord) -> None:
        self._check_finite(record)  # a diverged iteration never counts as done
        self.iterations_done += 1
        hooks = self._hooks
        if hooks is None:  # a plain learn() call: no hooks to serve
            return
        row = hooks.rollout_metrics()
        row.update({f"policy/loss_{name}": float(value) for name, value in record.losses.items()})
        row["policy/learning_rate"] = record.learning_rate
        row["policy/action_std"] = float(self.alg.get_policy().output_std.detach().mean())
        row["policy/collection_time_s"] = record.collection_time_s
        row["policy/update_time_s"] = record.update_time_s
        row["policy/explained_variance"] = record.explained_variance
        row["policy/wall_time_s"] = time.perf_counter() - self._start
        self._log(hooks, row)
        self._summary = TrainingSummary(self.iterations_done, row, self._summary.last_evaluation)
        since_start = self.iterations_done - self._first
        if since_start % hooks.eval_interval == 0 or self.iterations_done == self._total:
            self._evaluate_and_checkpoint(hooks)

    def _evaluate_and_checkpoint(self, hooks: RunnerHooks) -> None:
        if hooks.evaluate is not None:
            metrics = hooks.evaluate(self, self.iterations_done)
            self._log(hooks, metrics)
            self._summary = TrainingSummary(self.iterations_done, self._summary.last_iteration, metrics)
        if hooks.checkpoint is not None:
            infos = {"completed_iterations": self.iterations_done, **hooks.checkpoint_infos}
            if hooks.resume_state is not None:
                infos["resume"] = hooks.resume_state()
            atomic_write(hooks.checkpoint, lambda tmp: self.save(str(tmp), infos=infos))

    def _log(self, hooks: RunnerHooks, row: dict[str, float]) -> None:
        hooks.logger.log(self.iterations_done, row)
        if hooks.progress is not None:
            hooks.progress({"iteration": self.iterations_done, "total": self._total, **row})
