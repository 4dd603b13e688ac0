"""``ImaginationConfig``: the settings of the imagined environment (``imagination.*`` of the MOPO-PPO configs), and
the check that a world model and a task fit them."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Literal, get_args, get_type_hints

from envs.task import Task
from worldmodel.checkpoint import LoadedWorldModel
from worldmodel.config import ConfigError
from worldmodel.uncertainty import Estimator

MAX_PENALTY_RATIO = 100.0
"""Default bound of u / u_ref inside the penalty (mopo/penalty.py says why 100)."""

UncertaintyKind = Estimator
PredictionKind = Literal["random_head", "mean", "sample"]
TerminationKind = Literal["task", "learned", "either"]
StartSplit = Literal["train", "val"]
PenaltyMode = Literal["normalized", "reward_scaled", "raw"]


@dataclass
class ImaginationConfig:
    """The imagined environment (``imagination.*`` in the MOPO-PPO configs)."""

    num_envs: int = 4096
    """N, imagined rollouts stepped in parallel on one device."""
    horizon: int = 160
    """Time-out of an imagined episode, in steps (``max_episode_length``)."""
    history: int = 32
    """Rows of the real start span: the GRU is warmed on the first ``history - 1`` (state, action) pairs and the
    last state is the env's current state (``mopo/imagination.py``). At least 2."""
    penalty_lambda: float = 1.0
    """lambda of the penalized reward (>= 0; 0 = no penalty); see ``penalty``."""
    penalty: PenaltyMode = "normalized"
    """``normalized``: ``r - lambda * u / u_ref``, u_ref the world model's reference uncertainty
    (:func:`worldmodel.reference.reference_uncertainty`), so lambda = 1 costs one reward unit per step at the
    calibrated uncertainty; ``reward_scaled``: ``r - lambda * r_scale * u / u_ref``, r_scale the std of the data's
    per-step reward, so lambda = 1 costs one typical reward change per step at the calibrated uncertainty
    (:mod:`mopo.penalty` says why); ``raw``: ``r - lambda * u`` (lambda then carries the units of u)."""
    reference_step: int = 2
    """Forecast step of u_ref when it is a validation or measured value (not a calibrated threshold T); 2 is the
    paper's anchor."""
    max_penalty_ratio: float = MAX_PENALTY_RATIO
    """u enters the penalty clipped at ``max_penalty_ratio * u_ref`` (:mod:`mopo.penalty` says why 100), so PPO never
    sees an unbounded reward from a model whose predictions explode."""
    truncate_kappa: float | None = None
    """kappa: an imagined episode ends as a time-out (PPO bootstraps it) at the first step whose u exceeds
    ``kappa * u_ref``; None (default) never truncates on uncertainty."""
    uncertainty: UncertaintyKind = "disagreement"
    """``disagreement``: the paper's epistemic variance of the members' means (what truncation and calibration
    measure); ``max_std``: MOPO's max over members of the norm of the predicted std."""
    prediction: PredictionKind = "random_head"
    """State the policy sees: ``random_head`` one member drawn per episode; ``mean`` the ensemble mean; ``sample``
    a sample of the drawn member's Gaussian (``mopo/imagination.py`` for how it continues)."""
    termination: TerminationKind = "task"
    """``task``: the task's termination of the predicted state; ``learned``: the model's termination head
    (needs a model trained with one); ``either``: their OR."""
    range_margin: float = 0.5
    """m: a state dim leaves the data's range outside ``[min - m w, max + m w]``, ``w = max(max - min, std)`` of the
    training states (>= 0; ``inf`` disables the check)."""
    start_split: StartSplit = "train"
    """Split whose segments give the start histories (used by :func:`mopo.imagination.make_imagination_env`)."""
    seed: int = 0
    """Seeds the start-span draws (NumPy) and the head draws and samples (torch, on the device)."""
    device: str = "auto"
    """``auto`` (CUDA when present), ``cpu`` or ``cuda[:i]``; the world model is moved there."""

    def __post_init__(self) -> None:
        hints = get_type_hints(type(self))
        for f in dataclasses.fields(self):
            allowed = get_args(hints[f.name])
            if getattr(hints[f.name], "__origin__", None) is Literal and getattr(self, f.name) not in allowed:
                raise ConfigError(
                    f"imagination.{f.name}: expected one of {allowed}, got {getattr(self, f.name)!r}; fix the config"
                )
        kappa = self.truncate_kappa
        checks = [
            (self.num_envs >= 1, f"num_envs must be >= 1, got {self.num_envs}"),
            (self.horizon >= 1, f"horizon must be >= 1, got {self.horizon}"),
            (self.history >= 2, f"history must be >= 2 (at least one warm-up pair), got {self.history}"),
            (
                math.isfinite(self.penalty_lambda) and self.penalty_lambda >= 0,
                f"penalty_lambda: λ must be a finite number >= 0, got {self.penalty_lambda}",
            ),
            (self.reference_step >= 1, f"reference_step must be a forecast step >= 1, got {self.reference_step}"),
            (kappa is None or kappa > 0, f"truncate_kappa must be > 0 or null (off), got {kappa}"),
            (
                math.isfinite(self.max_penalty_ratio) and self.max_penalty_ratio > 0,
                f"max_penalty_ratio must be a finite number > 0, got {self.max_penalty_ratio}",
            ),
            (self.range_margin >= 0, f"range_margin must be >= 0 (inf disables), got {self.range_margin}"),
        ]
        for ok, message in checks:
            if not ok:
                raise ConfigError(f"imagination.{message}")


def check_compatible(config: ImaginationConfig, world_model: LoadedWorldModel, task: Task) -> None:
    """Raises ConfigError when the model does not fit the task or the configured termination."""
    model, meta = world_model.model, world_model.meta
    if (meta.task, meta.state_dim, meta.action_dim) != (task.name, task.state_dim, task.action_dim):
        raise ConfigError(
            f"imagination: the world model was trained on task {meta.task!r} (D={meta.state_dim}, "
            f"A={meta.action_dim}) but the task is {task.name!r} (D={task.state_dim}, A={task.action_dim}); "
            "use a world model of this task"
        )
    if config.termination != "task" and not model.has_termination:
        raise ConfigError(
            f"imagination.termination={config.termination!r} needs a world model with a termination head "
            f"({world_model.path} has none); use termination=task"
        )
    if task.contact_dim > 0 and model.contact_dim != task.contact_dim:
        raise ConfigError(
            f"imagination: task {task.name!r} computes its reward from {task.contact_dim} contact flags but the "
            f"world model {world_model.path} has a contact head of {model.contact_dim}; train it on a dataset "
            "with contacts (the contact head is built from the dataset metadata)"
        )
