"""``SimEvaluator``: a policy in imagination and in the MuJoCo simulator from the same start states (paper, App. C).

The evaluator rolls a deterministic policy (its mean action) out for ``horizon`` steps (default 160, the
imagination depth) from N held-out starts, once through a world-model backend and once through the simulator
(:mod:`mopo.evaluation.backends`), and compares the two (:mod:`mopo.evaluation.backend_comparison`):

- imagined return with and without the penalty (``lambda * u / u_ref``, :mod:`mopo.imagination.penalty`: the
  imagination's own penalty, u_ref and r_scale resolved on the training split whatever split the starts come from, so
  the evaluated penalized return is the one PPO maximizes and the offline selection scores), the simulated return and
  the **gap**
  ``imagined - simulated`` (task reward on both sides; the paper's imagined-to-sim gap);
- mean ``u`` along the imagined rollouts, episode lengths and termination fractions on both sides;
- per-step state RMSE between the two trajectories in z-scored units (the world model's normalizer), over the
  starts alive on both sides at that step, overall and per named state group;
- the behaviour policy that collected the data (:mod:`mopo.evaluation.behaviour`): its training curve and its own
  continuation from the same starts; compare **per step** (``reward_per_step``), since its episodes run up to
  the simulator's time-out.

Shared by both sides, so a gap is model error and not a mismatch: the start histories (their last state is the
start state), the task context (commands, previous action, air time: the evaluator owns one per rollout, started
from the histories by ``task.reset_context`` and drawn from a generator seeded ``eval.seed``, so
both sides see the same commands at every step), the policy observation ``task.policy_observation(state,
context=...)``, the action clipping (non-finite -> 0, then the action box, as the imagination does), the reward
``task.reward(state, action, next_state, context=..., contacts=...)`` on raw states with the backend's contacts
(the simulator's measured flags; the world model's contact head), and the episode bookkeeping (a step counts while
the env has not terminated; the terminating step counts).
Termination is each backend's (the simulator: ``task.terminated``; the imagination: its configured rule plus its
range and finiteness checks). With :class:`~mopo.evaluation.backends.SimulatorBackend` on both sides the gap is exactly
zero (``SimEvaluator.from_world_model(..., oracle=True)``).

Start states: ``num_starts`` spans of ``history`` rows drawn without replacement (seeded) from every span of the
validation segments whose last row is not terminal. The spans need no data after the history: the data's
continuation is the behaviour policy's, not the evaluated one's.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import torch
from torch import Tensor

from envs.tasks.task import Task, make_task
from mopo.evaluation.backend_comparison import EvaluationResult, Rollout, compare
from mopo.evaluation.backends import DynamicsBackend, SimulatorBackend, WorldModelBackend
from mopo.evaluation.behaviour import behaviour_record
from mopo.imagination.config import ImaginationConfig
from mopo.imagination.data import ImaginationData
from mopo.imagination.episodes import END_CAUSES
from mopo.imagination.penalty import UncertaintyPenalty, resolve_penalty
from mopo.imagination.starts import draw_starts
from worldmodel.base.config import from_dict, merge, to_dict
from worldmodel.base.errors import ConfigError
from worldmodel.base.ranges import bounded, check_ranges
from worldmodel.data.normalizer import Normalizer
from worldmodel.data.windows import Batch
from worldmodel.run.checkpoint import LoadedWorldModel

TASK_CAUSE = END_CAUSES.index("task_terminations")
"""The end cause of a backend that reports none (the simulator: its own termination rule)."""

Policy = Callable[[Tensor], Tensor]
"""A deterministic policy: observations (N, O) -> actions (N, A)."""


@dataclass
class SimEvalConfig:
    """Which starts and how long (``eval.*`` of ``mopo evaluate``; ``sim_eval_*`` of ``mopo train-policy``)."""

    num_starts: int = bounded(64, low=1)
    """N start histories (fewer when the split has fewer spans)."""
    horizon: int = bounded(160, low=1)
    """Steps per rollout, at most the simulator's time-out."""
    split: Literal["val", "train"] = "val"
    """Segments the starts come from (held-out validation by default)."""
    seed: int = bounded(0, low=0)
    """Seeds the start draw and the simulators' resets."""

    def __post_init__(self) -> None:
        check_ranges(self, "eval")
        if self.split not in ("val", "train"):
            raise ConfigError(f"eval.split: expected 'val' or 'train', got {self.split!r}")


class SimEvaluator:
    """Rolls a policy out on an imagination backend and on the simulator from the same starts (module docstring).

    Args:
        config: Starts and horizon.
        task: The task (observation, reward, action box).
        normalizer: The world model's normalizer (z-scored RMSE; de-normalizes the start states).
        histories: The start spans, normalized, ``states`` (N, history, D); ``index`` holds their start rows.
        imagination: The backend under test (a :class:`~mopo.evaluation.backends.WorldModelBackend`, or a simulator for
        the
            oracle).
        simulator: The reference backend.
        penalty: The penalty of the imagined return (the imagination's own, :mod:`mopo.imagination.penalty`).
        setup: Plain data describing the evaluation (recorded in every result).
        behaviour: Summary of the behaviour policy (:func:`behaviour_summary`), or None.
    """

    def __init__(
        self,
        config: SimEvalConfig,
        task: Task,
        normalizer: Normalizer,
        histories: Batch,
        imagination: DynamicsBackend,
        simulator: DynamicsBackend,
        penalty: UncertaintyPenalty,
        setup: dict[str, Any] | None = None,
        behaviour: dict[str, Any] | None = None,
    ) -> None:
        count = histories.states.shape[0]
        if imagination.num_envs != count or simulator.num_envs != count:
            raise ValueError(
                f"SimEvaluator: {count} histories but backends of {imagination.num_envs} and {simulator.num_envs} envs"
            )
        if config.horizon > task.episode_length:
            raise ConfigError(
                f"eval.horizon={config.horizon} exceeds the simulator's time-out of {task.episode_length} steps; "
                "lower the horizon"
            )
        self.config = config
        self.task = task
        self.normalizer = normalizer
        self.histories = histories
        self.imagination = imagination
        self.simulator = simulator
        self.penalty = penalty
        self.setup = dict(setup or {})
        self.behaviour = behaviour
        self.device = histories.states.device
        self.action_low, self.action_high = task.action_bounds(self.device)

    @classmethod
    def from_world_model(
        cls,
        config: SimEvalConfig,
        imagination: ImaginationConfig,
        world_model: LoadedWorldModel,
        data: ImaginationData,
        task: Task | None = None,
        oracle: bool = False,
    ) -> SimEvaluator:
        """The usual evaluator: starts from ``config.split``, the world model behind ``imagination``.

        Args:
            config: Starts and horizon.
            imagination: Imagined-environment settings (λ, penalty, uncertainty kind, prediction, termination,
                history, device); ``num_envs`` and ``episode_length`` are set from ``config``, and uncertainty
                truncation is off (an evaluation compares full-horizon rollouts; a truncated env would restart
                mid-rollout).
            world_model: The loaded world model.
            data: Its dataset split (:func:`~mopo.evaluation.backends.load_imagination_data`).
            task: The task; None builds the world model's.
            oracle: Use a second simulator instead of the world model (the gap must be zero).

        Raises:
            ConfigError: If the split has no span of ``imagination.history`` rows.
        """
        task = task or make_task(world_model.meta.task)
        windows = data.val if config.split == "val" else data.train
        starts, histories = draw_starts(
            windows,
            imagination.history,
            config.num_starts,
            config.seed,
            f"eval: the {config.split} split",
            "lower imagination.history or use longer segments",
        )
        count, device = starts.size, histories.states.device
        normalizer = world_model.normalizer.to(device)
        simulator = SimulatorBackend(task, count, normalizer, config.seed, device)
        changes = {"episode_length": config.horizon, "num_envs": count, "truncate_kappa": None}
        imagined_config = from_dict(ImaginationConfig, merge(to_dict(imagination), changes), "eval imagination")
        penalty = resolve_penalty(imagined_config, world_model, data.train)  # PPO's: the training split's
        if oracle:
            backend: DynamicsBackend = SimulatorBackend(task, count, normalizer, config.seed, device)
            described: dict[str, Any] = {"backend": "simulator (oracle)"}
        else:
            model_backend = WorldModelBackend(
                imagined_config, world_model, task, windows, data.state_bounds, count, penalty
            )
            backend, described = model_backend, model_backend.describe()
        setup = _setup(config, imagination, world_model, data, starts.tolist(), penalty, described)
        behaviour = behaviour_record(data.dataset, starts, imagination.history, config.horizon, task)
        return cls(config, task, normalizer, histories, backend, simulator, penalty, setup, behaviour)

    @torch.no_grad()
    def rollout(self, backend: DynamicsBackend, policy: Policy) -> Rollout:
        """Rolls ``policy`` out on ``backend`` for ``config.horizon`` steps from the start histories."""
        horizon, task = self.config.horizon, self.task
        state = backend.reset(self.histories).to(self.device)
        count = state.shape[0]
        generator = torch.Generator(device=self.device).manual_seed(self.config.seed)
        context = task.initial_context(count, self.device, generator)
        actions = self.normalizer.denormalize_actions(self.histories.actions.to(self.device))
        contacts = None if self.histories.contacts is None else self.histories.contacts.to(self.device)
        task.reset_context(context, torch.arange(count, device=self.device), generator, actions, contacts)
        states = [state]
        rewards = torch.zeros(horizon, count, device=self.device)
        uncertainty = torch.zeros(horizon, count, device=self.device)
        alive = torch.zeros(horizon, count, dtype=torch.bool, device=self.device)
        native: list[Tensor] = []
        terms: dict[str, Tensor] = {}
        running = torch.ones(count, dtype=torch.bool, device=self.device)
        end_cause = torch.full((count,), -1, dtype=torch.long, device=self.device)
        for t in range(horizon):
            action = policy(task.policy_observation(state, context=context)).to(self.device, torch.float32)
            if tuple(action.shape) != (count, task.action_dim):
                raise ValueError(
                    f"SimEvaluator: the policy returned actions of shape {tuple(action.shape)}, "
                    f"expected ({count}, {task.action_dim})"
                )
            action = torch.clamp(torch.nan_to_num(action, nan=0.0), self.action_low, self.action_high)
            step = backend.step(action)
            next_state = step.next_state.to(self.device)
            contacts = None if step.contacts is None else step.contacts.to(self.device)
            rewards[t], step_terms = task.reward(state, action, next_state, context=context, contacts=contacts)
            for name, value in step_terms.items():
                terms.setdefault(name, torch.zeros(horizon, count, device=self.device))[t] = value
            task.advance_context(context, action, contacts, generator)
            uncertainty[t] = step.uncertainty.to(self.device)
            alive[t] = running
            if "native_reward" in step.extras:
                native.append(step.extras["native_reward"].to(self.device))
            ends = running & step.terminated.to(self.device)
            cause = step.extras.get("end_cause")
            end_cause = torch.where(ends, TASK_CAUSE if cause is None else cause.to(self.device), end_cause)
            running = running & ~ends
            states.append(next_state)
            state = next_state
        return Rollout(
            states=torch.stack(states),
            rewards=rewards,
            uncertainty=uncertainty,
            alive=alive,
            terminated=~running,
            native_rewards=torch.stack(native) if len(native) == horizon else None,
            end_cause=end_cause,
            reward_terms=terms,
        )

    def evaluate(self, policy: Policy) -> EvaluationResult:
        """Both rollouts and their comparison."""
        imagined = self.rollout(self.imagination, policy)
        simulated = self.rollout(self.simulator, policy)
        result = compare(imagined, simulated, self.normalizer, self.task, self.penalty)
        result.per_start["start_row"] = self.histories.index.cpu().tolist()
        result.setup = self.setup
        result.behaviour = self.behaviour
        return result

    def close(self) -> None:
        self.imagination.close()
        self.simulator.close()


def _setup(
    config: SimEvalConfig,
    imagination: ImaginationConfig,
    world_model: LoadedWorldModel,
    data: ImaginationData,
    start_rows: list[int],
    penalty: UncertaintyPenalty,
    described: dict[str, Any],
) -> dict[str, Any]:
    """Plain data describing an evaluation (``setup`` of every result): starts, λ, penalty, model, data, backend."""
    return {
        "eval": to_dict(config),
        "num_starts": len(start_rows),
        "history": imagination.history,
        "start_rows": start_rows,
        "penalty_lambda": imagination.penalty_lambda,
        "uncertainty": imagination.uncertainty,
        "penalty": penalty.describe(),
        "world_model": str(world_model.path),
        "dataset": str(data.dataset.path),
        "imagination": described,
    }
