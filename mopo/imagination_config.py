"""``ImaginationConfig``: the settings of the imagined environment (``imagination.*`` of the MOPO-PPO configs), and
the check that a world model and a task fit them."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import ClassVar, Literal, get_args, get_type_hints

from envs.task import Task
from mopo.imagination_events import EventsConfig
from worldmodel.checkpoint import LoadedWorldModel
from worldmodel.errors import ConfigError
from worldmodel.ranges import bounded, check_ranges
from worldmodel.uncertainty import Estimator

MAX_PENALTY_RATIO = 100.0
"""Default bound of u / u_ref inside the penalty (mopo/penalty.py says why 100)."""

UncertaintyKind = Estimator
PredictionKind = Literal["random_head", "mean", "sample"]
TerminationKind = Literal["task", "learned", "either"]
StartSplit = Literal["train", "val"]
PenaltyMode = Literal["normalized", "reward_scaled", "raw"]
RejectedEnd = Literal["time_out", "termination"]


@dataclass
class ImaginationConfig:
    """The imagined environment (``imagination.*`` in the MOPO-PPO configs)."""

    RENAMED: ClassVar[dict[str, str]] = {"horizon": "episode_length"}
    """Keys renamed since (``horizon`` read like the world model's rollout-truncation horizon); a config that still
    uses one is refused with the new name (:func:`worldmodel.config.from_dict`), a saved one is upgraded."""

    num_envs: int = bounded(4096, low=1)
    """N, imagined rollouts stepped in parallel on one device."""
    episode_length: int = bounded(160, low=1)
    """Time-out of an imagined episode, in steps (rsl-rl's ``max_episode_length``; PPO bootstraps it). Not the
    world model's rollout-truncation horizon (``truncation.*`` of ``mopo train-wm``)."""
    history: int = bounded(32, low=2)
    """Rows of the real start span: the GRU is warmed on the first ``history - 1`` (state, action) pairs and the
    last state is the env's current state (``mopo/imagination.py``). At least 2."""
    penalty_lambda: float = bounded(1.0, low=0)
    """lambda of the penalized reward (>= 0; 0 = no penalty); see ``penalty``."""
    penalty: PenaltyMode = "normalized"
    """``normalized``: ``r - lambda * u / u_ref``, u_ref the world model's reference uncertainty
    (:func:`worldmodel.reference.reference_uncertainty`: the final model's mean u at ``reference_step`` over the
    training windows), so lambda = 1 costs one reward unit per step at u = u_ref; ``reward_scaled``:
    ``r - lambda * r_scale * u / u_ref``, r_scale the std of the training data's per-step reward, so lambda = 1
    costs one typical reward change per step at u = u_ref
    (:mod:`mopo.penalty` says why); ``raw``: ``r - lambda * u`` (lambda then carries the units of u)."""
    reference_step: int = bounded(2, low=1)
    """Forecast step k of u_ref, the final model's mean u at step k over the training windows, for every model type
    (:data:`worldmodel.reference.DEFINITION`); 2 is the paper's anchor."""
    max_penalty_ratio: float = bounded(MAX_PENALTY_RATIO, low=0, open_low=True)
    """u enters the penalty clipped at ``max_penalty_ratio * u_ref`` (:mod:`mopo.penalty` says why 100), so PPO never
    sees an unbounded reward from a model whose predictions explode."""
    truncate_kappa: float | None = bounded(None, low=0, open_low=True, none=True)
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
    range_margin: float = bounded(0.5, low=0, finite=False)
    """m: a state dim leaves the data's range outside ``[min - m w, max + m w]``, ``w = max(max - min, std)`` of the
    training states (>= 0; ``inf`` disables the check)."""
    rejected_end: RejectedEnd = "time_out"
    """How a step the range guard rejects (non-finite or out of the data's range) ends its episode. ``time_out``
    (default): as a time-out, which PPO bootstraps with the value of the state the policy acted in, and the step
    earns the worst per-step reward the data shows (u at the penalty's bound as always), so leaving the data is
    never cheaper than staying, at every lambda (``mopo/imagination_step.py`` says why). ``termination``: a terminal
    step with the task's reward of the clamped state, the rule before that choice; at lambda = 0 it makes leaving
    the data a free end of every episode whose rewards are still negative, which PPO learns to take (RESULTS.md)."""
    events: EventsConfig = field(default_factory=EventsConfig)
    """Training events: command resampling inside episodes, pushes, observation noise (``mopo/imagination_events.py``;
    all off by default). Evaluations run without them (:func:`without_events`)."""
    start_split: StartSplit = "train"
    """Split whose segments give the start histories (used by :func:`mopo.imagination_factory.make_imagination_env`)."""
    seed: int = bounded(0, low=0)
    """Seeds the start-span draws (NumPy) and the head draws and samples (torch, on the device)."""
    device: str = "auto"
    """``auto`` (CUDA when present), ``cpu`` or ``cuda[:i]``; the world model is moved there."""
    compile_step: bool = False
    """``torch.compile`` the world model's step, which fuses the GRU gates and the heads' elementwise work
    (BENCHMARKS.md: the paper model's step at N = 4096 on 2 CPU threads). The first step compiles (seconds on a
    CPU, needs a C++ compiler there); the numbers equal the eager step's to float rounding."""

    def __post_init__(self) -> None:
        hints = get_type_hints(type(self))
        for f in dataclasses.fields(self):
            allowed = get_args(hints[f.name])
            if getattr(hints[f.name], "__origin__", None) is Literal and getattr(self, f.name) not in allowed:
                raise ConfigError(
                    f"imagination.{f.name}: expected one of {allowed}, got {getattr(self, f.name)!r}; fix the config"
                )
        check_ranges(self, "imagination")


def without_events(config: ImaginationConfig) -> ImaginationConfig:
    """``config`` with every training event off: what the evaluations in the world model run, as the simulator's
    evaluation runs MuJoCo undisturbed."""
    return dataclasses.replace(config, events=EventsConfig())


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
