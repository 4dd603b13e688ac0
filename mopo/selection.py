"""Offline checkpoint selection for MOPO-PPO: candidates scored in imagination, never in the simulator (App. C).

At every candidate iteration of a ``train-policy`` run (the simulator-evaluation points: every
``sim_eval_interval`` iterations and the last) the current policy becomes a candidate: its actor weights are saved
to ``candidates/iteration_NNNNNN.pt`` (small MLPs) together with its offline score, and the run exports the
candidate with the best score (:func:`choose`), not the last policy.

The score (:class:`CandidateScorer`, criterion :data:`CRITERION`) is the **penalized imagined return** (raw return
- λ·u/u_ref, the objective PPO maximizes) of the deterministic policy over ``sim_eval_horizon`` steps from
``selection_starts`` fixed start histories of the **training** split, rolled out by the evaluator's own rollout
(:meth:`mopo.sim_evaluator.SimEvaluator.rollout`) on the world model only. It is preferred to the training metric
``imagination/episode_return`` averaged over the last iterations because

- every candidate is scored from the same starts at the same horizon, so a difference is the policy's, not the
  draw's; the training metric mixes different starts and episode lengths across iterations;
- it scores the deterministic (mean-action) policy that is exported and evaluated, not the stochastic one PPO
  collects with;
- it counts whole fixed-horizon rollouts, whereas the training metric averages only the episodes that happened to
  end in an iteration (biased towards early terminations, NaN when none ended);
- it costs one world-model rollout of ``selection_starts x horizon`` steps per candidate, small against training.

The score also holds the **confident return** (:func:`confident_return`), the criterion of the offline λ rule
across a sweep (:mod:`mopo.lambda_rule`): the penalized return is the right criterion between checkpoints of one
run (one λ), but across runs it falls with λ by construction.

The training split is used because the validation starts are the simulator evaluation's: nothing the simulator
sees enters the choice. The penalty is the imagination's, resolved on the training split as in PPO and in the
simulator evaluation (:func:`mopo.penalty.resolve_penalty`). :func:`hindsight` reads the candidates' simulator
evaluations (``sim_eval/``, held-out ``val`` starts) only afterwards, to show what the offline choice cost:
``regret`` = best simulated return over the candidates - the selected candidate's simulated return (>= 0).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from envs.task import Task
from mopo.backend_comparison import Rollout
from mopo.dynamics import ImaginationData, WorldModelBackend
from mopo.imagination_config import ImaginationConfig
from mopo.sim_evaluator import Policy, SimEvalConfig, SimEvaluator
from mopo.starts import draw_starts
from worldmodel.checkpoint import LoadedWorldModel
from worldmodel.config import replace
from worldmodel.io import atomic_torch_save
from worldmodel.safe_load import load_weights_only

CRITERION = "offline_penalized_return"
"""Name of the selection criterion recorded with every choice (module docstring)."""
CANDIDATES = "candidates"
"""Folder of the candidate files inside a run folder."""


def candidate_path(run_dir: Path, iteration: int) -> Path:
    """``run_dir/candidates/iteration_NNNNNN.pt``."""
    return Path(run_dir) / CANDIDATES / f"iteration_{iteration:06d}.pt"


class CandidateScorer:
    """Scores policies by their penalized imagined return from fixed training-split starts (module docstring).

    Args:
        config: Number of starts, horizon and seed; its ``split`` must be ``train``.
        imagination: The run's imagined-env settings (λ, penalty, uncertainty kind, history, device); uncertainty
            truncation is off, as in the simulator evaluation (full-horizon rollouts).
        world_model: The loaded world model.
        data: Its dataset split.
        task: The task.

    Raises:
        ConfigError: If the training split has no span of ``imagination.history`` rows.
    """

    def __init__(
        self,
        config: SimEvalConfig,
        imagination: ImaginationConfig,
        world_model: LoadedWorldModel,
        data: ImaginationData,
        task: Task,
    ) -> None:
        assert config.split == "train", "selection never uses the simulator evaluation's (val) starts"
        starts, histories = draw_starts(
            data.train,
            imagination.history,
            config.num_starts,
            config.seed,
            "selection: the train split",
            "lower imagination.history or set selection_starts=0",
        )
        count = starts.size
        settings = replace(imagination, episode_length=config.horizon, num_envs=count, truncate_kappa=None)
        self.backend = WorldModelBackend(settings, world_model, task, data.train, data.state_bounds, count)
        normalizer = world_model.normalizer.to(histories.states.device)
        # The evaluator is only ever rolled out on the world model; the backend fills its simulator slot too, so
        # no simulator exists during selection.
        self.evaluator = SimEvaluator(
            config, task, normalizer, histories, self.backend, self.backend, self.backend.env.penalty
        )

    def score(self, policy: Policy) -> dict[str, float]:
        """``penalized_return`` (the criterion), ``return``, ``episode_length`` and ``uncertainty_mean`` (u/u_ref)
        of ``policy`` in imagination, each the mean over the starts, and ``confident_return`` /
        ``confident_fraction`` (:func:`confident_return`)."""
        rollout = self.evaluator.rollout(self.backend, policy)
        penalty = self.evaluator.penalty
        steps = rollout.alive.sum().clamp(min=1)
        u_ref = penalty.reference.value if penalty.reference is not None else float("nan")
        confident, fraction = confident_return(rollout, u_ref)
        return {
            "penalized_return": float(rollout.returns(penalty).mean()),
            "return": float(rollout.returns().mean()),
            "episode_length": float(rollout.lengths.float().mean()),
            "uncertainty_mean": float((rollout.uncertainty * rollout.alive).sum() / steps) / u_ref,
            "confident_return": confident,
            "confident_fraction": fraction,
        }

    def close(self) -> None:
        self.backend.close()


def confident_return(rollout: Rollout, u_ref: float) -> tuple[float, float]:
    """The unpenalized imagined return over the starts where the model is confident, and the share of such starts.

    A start is confident when the mean u over its taken steps is at most u_ref (u/u_ref <= 1: no more uncertain than
    the final model two steps into its training data, :mod:`worldmodel.reference`). The return is the task reward
    alone: λ does not enter it, so unlike the penalized return it does not fall with λ by construction; and only
    the starts whose rollouts stay where the model is as certain as on its data count, so a policy that earns its
    imagined reward by exploiting the model where it is uncertain does not score with it. The set of confident
    starts depends on the policy (a cautious policy keeps more of them); the share is recorded beside the return.

    Args:
        rollout: Imagined rollouts of N starts (:class:`~mopo.backend_comparison.Rollout`).
        u_ref: The penalty's u_ref (NaN without one: no start is confident).

    Returns:
        (mean return over the confident starts, NaN when there is none; confident starts / N).
    """
    steps = rollout.alive.sum(dim=0).clamp(min=1)
    mean_u = (rollout.uncertainty * rollout.alive).sum(dim=0) / steps
    confident = mean_u <= u_ref
    returns = rollout.returns()[confident]
    value = float(returns.mean()) if returns.numel() else float("nan")
    return value, float(confident.float().mean())


def save_candidate(run_dir: Path, iteration: int, actor: nn.Module, score: dict[str, float]) -> Path:
    """Writes the actor's weights and its offline ``score`` to :func:`candidate_path` (atomically)."""
    data = {"iteration": iteration, "criterion": CRITERION, "score": score, "actor_state_dict": actor.state_dict()}
    return atomic_torch_save(candidate_path(run_dir, iteration), data)


def drop_candidates_after(run_dir: Path, iteration: int) -> None:
    """Removes candidates past ``iteration`` (a run restarting from its checkpoint, or from scratch, redoes them)."""
    for path in (Path(run_dir) / CANDIDATES).glob("iteration_*.pt"):
        if int(path.stem.removeprefix("iteration_")) > iteration:
            path.unlink()


def read_candidates(run_dir: Path) -> list[dict[str, Any]]:
    """Every candidate file of ``run_dir`` (weights included), by iteration, read weights-only.

    Raises:
        UnsafeFileError: If one refers to code or objects other than tensors and plain data (nothing of it ran).
        ConfigError: If one cannot be read.
    """
    files = sorted((Path(run_dir) / CANDIDATES).glob("iteration_*.pt"))
    return [load_weights_only(path, "policy candidate", "mopo train-policy", "cpu") for path in files]


def choose(candidates: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The candidate with the highest offline criterion (the later one on a tie); None without candidates.

    Reads nothing but the candidates' own offline scores.

    Returns:
        ``criterion``, ``selected_iteration``, ``selected_offline_return``, ``selected_confident_return`` (the
        chosen candidate's :func:`confident_return`; None in candidates scored before it existed) and
        ``candidates`` (``[{iteration, offline_return}]``).
    """
    if not candidates:
        return None
    scored = [(c["score"]["penalized_return"], c["iteration"]) for c in candidates]
    finite = [pair for pair in scored if np.isfinite(pair[0])] or scored
    best, iteration = max(finite)
    chosen = next(c for c in candidates if c["iteration"] == iteration)
    return {
        "criterion": CRITERION,
        "selected_iteration": iteration,
        "selected_offline_return": best,
        "selected_confident_return": chosen["score"].get("confident_return"),
        "candidates": [{"iteration": it, "offline_return": value} for value, it in scored],
    }


def hindsight(run_dir: Path, choice: dict[str, Any]) -> dict[str, Any]:
    """``choice`` with the candidates' simulated returns from ``sim_eval/`` (read after the choice).

    Adds ``selected_sim_return``, ``hindsight_iteration`` / ``hindsight_sim_return`` (the candidate with the best
    simulated return) and ``regret`` (hindsight - selected, >= 0); None where a candidate has no simulator
    evaluation.
    """
    simulated = {}
    for entry in choice["candidates"]:
        path = Path(run_dir) / "sim_eval" / f"iteration_{entry['iteration']:06d}.json"
        value = json.loads(path.read_text())["simulated"]["return_mean"] if path.is_file() else None
        simulated[entry["iteration"]] = value
    known = {it: value for it, value in simulated.items() if value is not None}
    selected = simulated.get(choice["selected_iteration"])
    best = max(known, key=known.__getitem__) if known else None
    return {
        **choice,
        "candidates": [{**entry, "sim_return": simulated[entry["iteration"]]} for entry in choice["candidates"]],
        "selected_sim_return": selected,
        "hindsight_iteration": best,
        "hindsight_sim_return": known.get(best) if best is not None else None,
        "regret": known[best] - selected if best is not None and selected is not None else None,
    }


@dataclass(frozen=True)
class Selected:
    """The exported policy's origin: the chosen candidate's weights and the selection record."""

    actor_state_dict: dict[str, torch.Tensor] | None
    """Weights to export; None exports the last policy (no candidates)."""
    record: dict[str, Any] | None
    """:func:`hindsight` of :func:`choose`, or None without candidates."""


def select(run_dir: Path) -> Selected:
    """Chooses among ``run_dir``'s candidates offline, then attaches the hindsight comparison."""
    candidates = read_candidates(run_dir)
    choice = choose(candidates)
    if choice is None:
        return Selected(None, None)
    weights = next(c["actor_state_dict"] for c in candidates if c["iteration"] == choice["selected_iteration"])
    return Selected(weights, hindsight(run_dir, choice))
