"""``SimEvaluator``: a policy in imagination and in the MuJoCo simulator from the same start states (paper, App. C).

``mopo evaluate policy=<run or policy.pt> world_model=<run or checkpoint.pt>`` rolls a deterministic policy (its
mean action) out for ``horizon`` steps (default 160, the imagination depth) from N held-out starts, once through a
world-model backend and once through the simulator (:mod:`mopo.dynamics`), and reports:

- imagined return with and without the penalty (``lambda * u / u_ref``, :mod:`mopo.penalty`: the imagination's
  own penalty, so the evaluated return is the one PPO maximizes), the simulated return and the **gap**
  ``imagined - simulated`` (task reward on both sides; the paper's imagined-to-sim gap);
- mean ``u`` along the imagined rollouts, episode lengths and termination fractions on both sides;
- per-step state RMSE between the two trajectories in z-scored units (the world model's normalizer), over the
  starts alive on both sides at that step, overall and per named state group;
- the behaviour policy that collected the data (``behaviour.jsonl`` beside the dataset folder, one row per PPO
  iteration): its last and best mean episode return and mean reward per step. Its episodes run up to the
  simulator's time-out (Ant: 1000 steps) while these rollouts run ``horizon`` steps, so compare **per step**:
  ``reward_per_step`` here (total reward / steps taken) against ``behaviour.*_mean_step_reward``;
  ``behaviour.*_return_at_horizon`` is that per-step reward times ``horizon``.

Shared by both sides, so a gap is model error and not a mismatch: the start histories (their last state is the
start state), the task context (commands, previous action, air time: the evaluator owns one per rollout, started
from the histories by ``task.reset_context`` and drawn from a generator seeded ``eval.seed``, so
both sides see the same commands at every step), the policy observation ``task.policy_observation(state,
context=...)``, the action clipping (non-finite -> 0, then the action box, as the imagination does), the reward
``task.reward(state, action, next_state, context=..., contacts=...)`` on raw states with the backend's contacts
(the simulator's measured flags; the world model's contact head), and the episode bookkeeping (a step counts while
the env has not terminated; the terminating step counts).
Termination is each backend's (the simulator: ``task.terminated``; the imagination: its configured rule plus its
range and finiteness checks). With :class:`~mopo.dynamics.SimulatorBackend` on both sides the gap is exactly
zero (``SimEvaluator.from_world_model(..., oracle=True)``).

Start states: ``num_starts`` spans of ``history`` rows drawn without replacement (seeded) from every span of the
validation segments whose last row is not terminal. The spans need no data after the history: the data's
continuation is the behaviour policy's, not the evaluated one's.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Literal

import numpy as np
import torch
from torch import Tensor

from envs.task import Task, make_task
from mopo.dynamics import (
    DynamicsBackend,
    ImaginationData,
    SimulatorBackend,
    WorldModelBackend,
    load_imagination_data,
)
from mopo.imagination import ImaginationConfig
from mopo.penalty import UncertaintyPenalty, resolve_penalty
from mopo.starts import draw_starts
from worldmodel.checkpoint import LoadedWorldModel, load_world_model
from worldmodel.config import ConfigError, ConfigFiles, from_dict, load_config, merge, replace, to_dict
from worldmodel.data import Batch, Normalizer
from worldmodel.dataset import TrajectoryDataset
from worldmodel.io import atomic_write_json, provenance, resolve_device, seed_everything
from worldmodel.metrics import read_jsonl
from worldmodel.uncertainty import UNITS

Policy = Callable[[Tensor], Tensor]
"""A deterministic policy: observations (N, O) -> actions (N, A)."""

POLICY_METADATA = "mopo.json"
"""Name of the metadata entry stored inside exported TorchScript policies (``_extra_files``)."""


@dataclass
class SimEvalConfig:
    """Which starts and how long (``eval.*`` of ``mopo evaluate``; ``sim_eval_*`` of ``mopo train-policy``)."""

    num_starts: int = 64
    """N start histories (fewer when the split has fewer spans)."""
    horizon: int = 160
    """Steps per rollout, at most the simulator's time-out."""
    split: Literal["val", "train"] = "val"
    """Segments the starts come from (held-out validation by default)."""
    seed: int = 0
    """Seeds the start draw and the simulators' resets."""

    def __post_init__(self) -> None:
        if self.num_starts < 1 or self.horizon < 1:
            raise ConfigError(
                f"eval: num_starts and horizon must be >= 1, got num_starts={self.num_starts}, horizon={self.horizon}"
            )
        if self.split not in ("val", "train"):
            raise ConfigError(f"eval.split: expected 'val' or 'train', got {self.split!r}")


@dataclass
class Rollout:
    """N rollouts of H steps on one backend.

    Attributes:
        states: Raw states s_0 .. s_H. Shape: (H + 1, N, D).
        rewards: Task reward of step t. Shape: (H, N).
        uncertainty: u of step t. Shape: (H, N).
        alive: Step t was taken before the env terminated (the terminating step included). Shape: (H, N) bool.
        terminated: The env terminated within H steps. Shape: (N,) bool.
        native_rewards: The simulator's own reward, when the backend reports it. Shape: (H, N) or None.
    """

    states: Tensor
    rewards: Tensor
    uncertainty: Tensor
    alive: Tensor
    terminated: Tensor
    native_rewards: Tensor | None = None

    @property
    def lengths(self) -> Tensor:
        """Steps taken per env, (N,) int64."""
        return self.alive.sum(dim=0)

    def returns(self, penalty: UncertaintyPenalty | None = None) -> Tensor:
        """Sum over taken steps of ``reward - penalty(u)`` (no penalty when None), (N,)."""
        rewards = self.rewards if penalty is None else self.rewards - penalty(self.uncertainty)
        return (rewards * self.alive).sum(dim=0)


@dataclass
class EvaluationResult:
    """Imagination vs simulation from the same starts; :meth:`to_dict` is the JSON report."""

    imagined: dict[str, Any]
    simulated: dict[str, Any]
    gap: dict[str, Any]
    state_rmse: dict[str, Any]
    per_start: dict[str, list]
    setup: dict[str, Any]
    behaviour: dict[str, Any] | None = None
    provenance: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """Plain, JSON-safe data (NaN becomes null)."""
        return _json_safe(
            {
                "setup": self.setup,
                "imagined": self.imagined,
                "simulated": self.simulated,
                "gap": self.gap,
                "state_rmse": self.state_rmse,
                "behaviour": self.behaviour,
                "per_start": self.per_start,
                "provenance": self.provenance,
            }
        )

    def metrics(self, prefix: str = "sim/") -> dict[str, float]:
        """Flat scalars for a :class:`~worldmodel.metrics.MetricLogger` (e.g. ``sim/return``, ``sim/gap``)."""
        return {
            f"{prefix}return": self.simulated["return_mean"],
            f"{prefix}episode_length": self.simulated["episode_length_mean"],
            f"{prefix}terminated_fraction": self.simulated["terminated_fraction"],
            f"{prefix}imagined_return": self.imagined["return_mean"],
            f"{prefix}imagined_penalized_return": self.imagined["penalized_return_mean"],
            f"{prefix}imagined_episode_length": self.imagined["episode_length_mean"],
            f"{prefix}imagined_uncertainty": self.imagined["uncertainty_mean"],
            f"{prefix}gap": self.gap["return"],
            f"{prefix}gap_penalized": self.gap["penalized_return"],
            f"{prefix}state_rmse_mean": self.state_rmse["mean"],
        }


class SimEvaluator:
    """Rolls a policy out on an imagination backend and on the simulator from the same starts (module docstring).

    Args:
        config: Starts and horizon.
        task: The task (observation, reward, action box).
        normalizer: The world model's normalizer (z-scored RMSE; de-normalizes the start states).
        histories: The start spans, normalized, ``states`` (N, history, D); ``index`` holds their start rows.
        imagination: The backend under test (a :class:`~mopo.dynamics.WorldModelBackend`, or a simulator for the
            oracle).
        simulator: The reference backend.
        penalty: The penalty of the imagined return (the imagination's own, :mod:`mopo.penalty`).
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
                history, device); ``num_envs`` and ``horizon`` are set from ``config``, and uncertainty truncation
                is off (an evaluation compares full-horizon rollouts; a truncated env would restart mid-rollout).
            world_model: The loaded world model.
            data: Its dataset split (:func:`~mopo.dynamics.load_imagination_data`).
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
        count = starts.size
        normalizer = world_model.normalizer.to(histories.states.device)
        device = histories.states.device
        simulator = SimulatorBackend(task, count, normalizer, config.seed, device)
        changes = {"horizon": config.horizon, "num_envs": count, "truncate_kappa": None}
        imagined_config = from_dict(ImaginationConfig, merge(to_dict(imagination), changes), "eval imagination")
        if oracle:
            backend: DynamicsBackend = SimulatorBackend(task, count, normalizer, config.seed, device)
            described: dict[str, Any] = {"backend": "simulator (oracle)"}
            penalty = resolve_penalty(imagined_config, world_model, data.train)
        else:
            model_backend = WorldModelBackend(imagined_config, world_model, task, windows, data.state_bounds, count)
            backend, described, penalty = model_backend, model_backend.describe(), model_backend.env.penalty
        setup = {
            "eval": to_dict(config),
            "num_starts": count,
            "history": imagination.history,
            "start_rows": starts.tolist(),
            "penalty_lambda": imagination.penalty_lambda,
            "uncertainty": imagination.uncertainty,
            "penalty": penalty.describe(),
            "world_model": str(world_model.path),
            "dataset": str(data.dataset.path),
            "imagination": described,
        }
        behaviour = behaviour_summary(Path(data.dataset.path).parent / "behaviour.jsonl", config.horizon, task) or {}
        behaviour["at_starts"] = behaviour_at_starts(data.dataset, starts, imagination.history, config.horizon)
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
        running = torch.ones(count, dtype=torch.bool, device=self.device)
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
            rewards[t], _ = task.reward(state, action, next_state, context=context, contacts=contacts)
            task.advance_context(context, action, contacts, generator)
            uncertainty[t] = step.uncertainty.to(self.device)
            alive[t] = running
            if "native_reward" in step.extras:
                native.append(step.extras["native_reward"].to(self.device))
            running = running & ~step.terminated.to(self.device)
            states.append(next_state)
            state = next_state
        return Rollout(
            states=torch.stack(states),
            rewards=rewards,
            uncertainty=uncertainty,
            alive=alive,
            terminated=~running,
            native_rewards=torch.stack(native) if len(native) == horizon else None,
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


def compare(
    imagined: Rollout, simulated: Rollout, normalizer: Normalizer, task: Task, penalty: UncertaintyPenalty
) -> EvaluationResult:
    """Returns, gap, lengths and per-step z-scored state RMSE of two rollouts from the same starts; the imagined
    penalized return subtracts ``penalty(u)`` of every taken step."""

    def side(rollout: Rollout, penalized: bool) -> dict[str, Any]:
        returns = rollout.returns()
        steps = rollout.alive.sum()
        summary = {
            "return_mean": float(returns.mean()),
            "return_std": float(returns.std(unbiased=False)),
            "episode_length_mean": float(rollout.lengths.float().mean()),
            "terminated_fraction": float(rollout.terminated.float().mean()),
            "reward_per_step": float((rollout.rewards * rollout.alive).sum() / steps.clamp(min=1)),
        }
        if penalized:
            summary["penalized_return_mean"] = float(rollout.returns(penalty).mean())
            summary["uncertainty_mean"] = float((rollout.uncertainty * rollout.alive).sum() / steps.clamp(min=1))
            summary["uncertainty_estimator"] = penalty.estimator
            summary["uncertainty_units"] = UNITS[penalty.estimator]
            summary["uncertainty_per_step"] = _masked_mean(rollout.uncertainty, rollout.alive)
        if rollout.native_rewards is not None:
            summary["native_return_mean"] = float((rollout.native_rewards * rollout.alive).sum(dim=0).mean())
        return summary

    both = imagined.alive & simulated.alive  # (H, N)
    z_imagined = normalizer.normalize_states(imagined.states[1:])
    z_simulated = normalizer.normalize_states(simulated.states[1:])
    squared = (z_imagined - z_simulated).square()  # (H, N, D)
    squared = torch.where(both.unsqueeze(-1), squared, torch.zeros_like(squared))
    per_step = _masked_rmse(squared.mean(dim=-1), both)
    groups = {name: _masked_rmse(squared[..., part].mean(dim=-1), both) for name, part in task.layout.slices.items()}
    valid = both.sum(dim=1)
    total = float(squared.mean(dim=-1).sum() / valid.sum().clamp(min=1))
    imagined_returns, simulated_returns = imagined.returns(), simulated.returns()
    penalized = imagined.returns(penalty)
    return EvaluationResult(
        imagined=side(imagined, penalized=True),
        simulated=side(simulated, penalized=False),
        gap={
            "return": float((imagined_returns - simulated_returns).mean()),
            "penalized_return": float((penalized - simulated_returns).mean()),
            "relative": float(
                (imagined_returns - simulated_returns).mean() / simulated_returns.abs().mean().clamp(min=1e-8)
            ),
        },
        state_rmse={
            "per_step": per_step,
            "mean": math.sqrt(total) if valid.sum() > 0 else math.nan,
            "groups": groups,
            "valid_starts": valid.tolist(),
            "units": "z-scored (world model normalizer), over starts alive on both sides",
        },
        per_start={
            "imagined_return": imagined_returns.tolist(),
            "imagined_penalized_return": penalized.tolist(),
            "simulated_return": simulated_returns.tolist(),
            "imagined_length": imagined.lengths.tolist(),
            "simulated_length": simulated.lengths.tolist(),
            "imagined_terminated": imagined.terminated.tolist(),
            "simulated_terminated": simulated.terminated.tolist(),
        },
        setup={},
    )


def _masked_rmse(squared: Tensor, mask: Tensor) -> list[float]:
    """sqrt of the mean over the masked envs of each step; (H, N), (H, N) bool -> H floats (NaN where none)."""
    counts = mask.sum(dim=1)
    sums = (squared * mask).sum(dim=1)
    return [math.sqrt(float(s) / int(c)) if int(c) > 0 else math.nan for s, c in zip(sums, counts, strict=True)]


def _masked_mean(values: Tensor, mask: Tensor) -> list[float]:
    counts = mask.sum(dim=1)
    sums = (values * mask).sum(dim=1)
    return [float(s) / int(c) if int(c) > 0 else math.nan for s, c in zip(sums, counts, strict=True)]


def _json_safe(value: Any) -> Any:
    if isinstance(value, dict):
        return {key: _json_safe(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(item) for item in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def behaviour_at_starts(dataset: TrajectoryDataset, starts: np.ndarray, history: int, horizon: int) -> dict[str, Any]:
    """The behaviour policy's own continuation from the evaluation's starts, read from the recorded rewards.

    A rollout from start row r begins at row ``r + history - 1`` (the last history row); the behaviour policy's
    return from there is the sum of the dataset's rewards over the next ``horizon`` recorded steps. It is
    complete where the segment holds ``horizon`` steps after the start or ends in a termination within them (a
    segment cut at its cap or at a time-out would understate it, so those starts are left out of the return).

    Args:
        dataset: The dataset of the starts (format 2: ``rewards`` stored).
        starts: (K,) global start rows of the histories.
        history: Rows per history.
        horizon: Steps per rollout.

    Returns:
        ``return_at_starts`` (mean over the complete starts, None when none is), ``complete_starts``, ``starts``,
        ``reward_per_step_at_starts`` (over every recorded step within the horizon) and ``horizon``; or
        ``{"missing": ...}`` for a dataset without rewards.
    """
    if dataset.rewards is None:
        return {"missing": f"{dataset.path} stores no rewards (dataset format 1); recollect to compare from the starts"}
    first = np.asarray(starts, dtype=np.int64) + history - 1
    segment = np.searchsorted(dataset.segment_starts, first, side="right") - 1
    last = dataset.segment_starts[segment].astype(np.int64) + dataset.segment_lengths[segment] - 1
    steps = np.minimum(last - first, horizon)  # (K,) recorded transitions after each start
    offsets = np.arange(horizon)
    mask = offsets[None, :] < steps[:, None]
    rows = np.minimum(first[:, None] + offsets[None, :], len(dataset.rewards) - 1)
    rewards = np.where(mask, np.asarray(dataset.rewards[rows.reshape(-1)]).reshape(rows.shape), 0.0)
    terminated = np.zeros_like(mask[:, 0]) if dataset.terminated is None else np.asarray(dataset.terminated[last]) > 0
    complete = (steps >= horizon) | (terminated & (last - first <= horizon))
    returns = rewards.sum(axis=1)
    return {
        "return_at_starts": float(returns[complete].mean()) if complete.any() else None,
        "complete_starts": int(complete.sum()),
        "starts": int(first.size),
        "reward_per_step_at_starts": float(rewards.sum() / max(int(steps.sum()), 1)),
        "horizon": horizon,
    }


def behaviour_summary(path: Path, horizon: int, task: Task) -> dict[str, Any] | None:
    """The behaviour policy's returns from ``behaviour.jsonl`` (``envs.collect``), or None when it is missing.

    Returns:
        ``iterations``, ``last_mean_return`` / ``best_mean_return`` (episode returns, episodes of up to
        ``task.episode_length`` steps), ``last_mean_step_reward`` / ``best_mean_step_reward`` (reward per
        simulator step over a PPO rollout) and ``*_return_at_horizon`` (per-step reward x ``horizon``).
    """
    if not path.is_file():
        return None
    rows = read_jsonl(path)
    returns = [row["mean_return"] for row in rows if row.get("mean_return") is not None]
    step_rewards = [row["mean_step_reward"] for row in rows if row.get("mean_step_reward") is not None]
    if not step_rewards:
        return None
    return {
        "path": str(path),
        "iterations": len(rows),
        "episode_length_limit": task.episode_length,
        "last_mean_return": returns[-1] if returns else None,
        "best_mean_return": max(returns) if returns else None,
        "last_mean_step_reward": step_rewards[-1],
        "best_mean_step_reward": max(step_rewards),
        "last_return_at_horizon": step_rewards[-1] * horizon,
        "best_return_at_horizon": max(step_rewards) * horizon,
        "note": f"episode returns cover up to {task.episode_length} steps; compare per step (reward_per_step)",
    }


# ----------------------------------------------------------------------------------------------------------
# `mopo evaluate`
# ----------------------------------------------------------------------------------------------------------


@dataclass
class EvaluateConfig:
    """``mopo evaluate policy=<run or policy.pt> [world_model=...] [lambda=...] [eval.horizon=160 ...]``."""

    ALIASES: ClassVar[dict[str, str]] = {"lambda": "imagination.penalty_lambda"}
    """Top-level aliases :func:`worldmodel.config.load_config` maps to their keys."""

    policy: str = ""
    """A TorchScript policy (``exported/policy.pt``) or a ``mopo train-policy`` run folder (its export is used, and
    its world model and imagination settings are the defaults of this config)."""
    world_model: str = ""
    """World-model run folder or checkpoint; empty takes the one the policy run was trained in."""
    data_path: str = ""
    """The dataset folder, when it moved since world-model training; empty uses the recorded one."""
    imagination: ImaginationConfig = field(default_factory=ImaginationConfig)
    """The imagination side (λ, uncertainty kind, prediction, termination, history); ``num_envs`` and
    ``horizon`` come from ``eval``."""
    eval: SimEvalConfig = field(default_factory=SimEvalConfig)
    """Starts and horizon."""
    seed: int = 0
    """Seeds torch / NumPy; the starts and the imagination draws use ``eval.seed`` / ``imagination.seed``."""
    device: str = "auto"
    """Device of the policy and the world model (``auto``, ``cpu``, ``cuda[:i]``); the simulator runs on the CPU."""
    out: str = ""
    """Result JSON; empty writes ``evaluation.json`` in the policy run folder (or beside the policy file)."""


def load_evaluate_config(files: ConfigFiles = None, overrides: list[str] | None = None) -> EvaluateConfig:
    """Defaults, then a policy run's recorded world model / imagination, then the YAML files, then ``key=value``.

    The policy is the one the files and overrides name; what its run recorded sits below them, so any of it can be
    overridden (``lambda=`` too: it maps to ``imagination.penalty_lambda`` within its own layer).
    """
    policy = load_config(EvaluateConfig, files, overrides).policy
    run = None
    if policy and (Path(policy) / "run.json").is_file():
        run = json.loads((Path(policy) / "run.json").read_text())
    elif policy and Path(policy).is_file():
        run = load_policy(policy)[1] or None  # an exported policy.pt carries its run's description
    recorded = None
    if run is not None and "world_model" in run:
        recorded = {"world_model": run["world_model"], "imagination": run["config"]["imagination"]}
    return load_config(EvaluateConfig, files, overrides, defaults=recorded)


def load_policy(path: str | Path, device: torch.device | str = "cpu") -> tuple[torch.jit.ScriptModule, dict]:
    """A TorchScript policy and its recorded metadata (``{}`` when none), from a file or a run folder.

    Raises:
        ConfigError: If no policy file is found.
    """
    path = Path(path)
    if path.is_dir():
        path = path / "exported" / "policy.pt"
    if not path.is_file():
        raise ConfigError(
            f"policy {path} does not exist; pass exported/policy.pt or a run folder of a finished mopo train-policy"
        )
    extra = {POLICY_METADATA: ""}
    module = torch.jit.load(str(path), map_location=device, _extra_files=extra)
    module.eval()
    metadata = json.loads(extra[POLICY_METADATA]) if extra[POLICY_METADATA] else {}
    return module, metadata


def evaluate_policy(config: EvaluateConfig) -> dict[str, Any]:
    """Runs ``mopo evaluate``: loads the policy and world model, evaluates, writes the JSON (atomically).

    Returns:
        The report (:meth:`EvaluationResult.to_dict`) with ``out`` (its path).

    Raises:
        ConfigError: On a missing policy or world model.
    """
    if not config.policy:
        raise ConfigError("evaluate: policy is empty; pass policy=<mopo train-policy run folder or policy.pt>")
    if not config.world_model:
        raise ConfigError(
            "evaluate: world_model is empty and the policy run records none; pass world_model=<run or checkpoint.pt>"
        )
    seed_everything(config.seed)
    device = resolve_device(config.device)
    policy, metadata = load_policy(config.policy, device)
    world_model = load_world_model(config.world_model, device)
    data = load_imagination_data(world_model, device, config.data_path or None)
    imagination = replace(config.imagination, device=str(device))
    evaluator = SimEvaluator.from_world_model(config.eval, imagination, world_model, data)
    try:
        result = evaluator.evaluate(policy)
    finally:
        evaluator.close()
    result.provenance = provenance(to_dict(config), seed=config.seed)
    result.setup["policy"] = str(config.policy)
    result.setup["policy_metadata"] = metadata
    report = result.to_dict()
    if isinstance(evaluator.imagination, WorldModelBackend):  # imagined episode ends by cause (restarts included)
        report["imagined"]["episode_ends"] = _json_safe(evaluator.imagination.env.episode_summary())
    policy_path = Path(config.policy)
    out = Path(config.out) if config.out else (policy_path if policy_path.is_dir() else policy_path.parent)
    if not config.out:
        out = out / "evaluation.json"
    atomic_write_json(out, report)
    report["out"] = str(out)
    return report
