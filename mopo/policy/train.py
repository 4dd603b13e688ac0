"""MOPO-PPO: rsl-rl PPO inside the world model with the uncertainty-penalized reward ``r - lambda * u`` (App. C).

``mopo train-policy --config configs/ant/mopo.yaml world_model=runs/wm lambda=1.0`` trains rsl-rl's
``OnPolicyRunner`` on an :class:`~mopo.imagination.env.ImaginationEnv`. ``lambda`` is accepted as an alias of
``imagination.penalty_lambda`` (a dataclass field cannot be named after the Python keyword; ``MopoConfig.ALIASES``,
mapped by :func:`worldmodel.base.config.load_config`).

The run is one ``learn`` of :class:`~mopo.policy.runner.MopoRunner` (rsl-rl's ``OnPolicyRunner`` with per-iteration
hooks; rsl-rl is not forked). Every ``sim_eval_interval`` iterations and after the last, the policy is evaluated in
the MuJoCo simulator and in imagination from the same held-out starts
(:class:`~mopo.evaluation.sim_evaluator.SimEvaluator`) and a checkpoint is written, so the imagined and the simulated
return of the paper's MOPO figure come out of one run.
At the same iterations the policy is saved as a candidate and scored offline, in imagination from training-split
starts (:mod:`mopo.policy.selection`); the exported policy is the candidate with the best offline score, chosen without
the simulator, and ``selection.json`` sets that choice beside the best candidate in hindsight (by simulated return).
Output folder ``run_dir``::

    run.json               config, provenance, λ, uncertainty kind, world model, imagined-env description
    metrics.jsonl          one row per PPO iteration (imagination/, policy/) at step = iterations done, and one
                           row per simulator evaluation (sim/) at the same step; TensorBoard events beside it
    checkpoint.pt          the latest runner checkpoint (``MopoRunner.save``; infos: iterations done, λ, ...)
    sim_eval/iteration_NNNNNN.json   the full SimEvaluator report of each evaluation
    candidates/iteration_NNNNNN.pt   the actor's weights at each evaluation point with its offline score
    selection.json         the offline choice, the best candidate in hindsight and the regret (mopo.policy.selection)
    exported/policy.pt     TorchScript deterministic policy of the selected candidate (observations (B, O) ->
                           actions (B, A)), metadata inside
    exported/policy.onnx   the same with a dynamic batch dimension (rsl-rl's own ONNX export fixes batch 1)
    exported/policy.json   the export's metadata (λ, uncertainty kind, world model, iterations)
    rsl_rl/                rsl-rl's TensorBoard events, its model_<it>.pt files and its console log

Resuming: a run folder with ``checkpoint.pt`` continues from it (``resume=true``, the default) after checking that
the config (:class:`~mopo.policy.mopo_config.MopoConfig`) agrees except for the keys in
:data:`~mopo.policy.mopo_config.RESUMABLE_CHANGES`; metric rows, candidates and simulator reports past the checkpoint
are dropped. Every checkpoint carries, beside PPO's weights and optimizer, the imagined envs as they stood
(:meth:`ImaginationEnv.state_dict`: states, rollout state, episodes, context, the training events' countdowns, the
last observation handed out, their generators) and the global generators
(:func:`~worldmodel.base.io.global_generator_states`, which PPO's action noise and minibatch order draw from).
Restored as the last step before training, they make a resumed run continue as the uninterrupted one would: the same
weights, candidates, reports, metric rows and exports, bit for bit, on the same device and thread count. Only
rsl-rl's own console and TensorBoard episode statistics (``rsl_rl/``) restart empty. A checkpoint of an earlier
version (or of another device) has no such state: its imagined envs restart from fresh histories drawn with
``seed + iterations done``, reproducible but not the uninterrupted run's.
"""

from __future__ import annotations

import contextlib
import functools
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from rsl_rl.runners import OnPolicyRunner
from tensordict import TensorDict

from envs.collection.ppo import rsl_rl_console, runner_config
from envs.sim.vec_env import VecEnvWrapper
from envs.tasks.task import Task, make_task
from mopo.evaluation.sim_evaluator import SimEvalConfig, SimEvaluator
from mopo.imagination.config import ImaginationConfig
from mopo.imagination.data import ImaginationData, load_imagination_data
from mopo.imagination.env import LOG_PREFIX, ImaginationEnv
from mopo.imagination.penalty import resolve_penalty
from mopo.policy.iteration_timing import IterationProfiler
from mopo.policy.mopo_config import RESUMABLE_CHANGES, MopoConfig, imagination_config
from mopo.policy.policy_file import export_policy
from mopo.policy.runner import MOPO_PPO, MopoRunner, RunnerHooks
from mopo.policy.selection import CandidateScorer, drop_candidates_after, save_candidate, select
from worldmodel.base.config import changed_keys, to_dict, upgrade
from worldmodel.base.errors import ConfigError
from worldmodel.base.io import (
    atomic_write_json,
    global_generator_states,
    provenance,
    resolve_device,
    restore_global_generator_states,
    seed_everything,
)
from worldmodel.base.lock import FolderLock
from worldmodel.base.metrics import MetricLogger, drop_rows_after
from worldmodel.base.safe_load import load_weights_only
from worldmodel.run.checkpoint import LoadedWorldModel, load_world_model

ProgressCallback = Callable[[dict[str, Any]], None]


class RolloutStatsVecEnv(VecEnvWrapper):
    """Passes an :class:`ImaginationEnv` through unchanged and accumulates its ``extras["log"]`` over a rollout.

    :meth:`pop` returns the rollout's ``imagination/`` metrics: per-step means (reward, penalty, uncertainty),
    termination counts summed, and per-episode means over the episodes that ended (NaN when none did), including
    ``imagination/episode_return`` = raw return - penalty (what PPO maximizes).
    """

    EPISODE_KEYS = ("episode_length", "episode_raw_return", "episode_penalty")

    def __init__(self, env: ImaginationEnv) -> None:
        super().__init__(env)
        self._logs: list[dict[str, torch.Tensor]] = []

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        obs, rewards, dones, extras = self.env.step(actions)
        self._logs.append(extras["log"])
        return obs, rewards, dones, extras

    def pop(self) -> dict[str, float]:
        """The metrics of the steps since the last call (and forgets them)."""
        logs, self._logs = self._logs, []
        metrics: dict[str, float] = {}
        for key in dict.fromkeys(k for log in logs for k in log):
            values = [log[key].reshape(-1).float() for log in logs if key in log]
            joined = torch.cat(values) if values else torch.zeros(0)
            name = key.removeprefix(LOG_PREFIX)
            if name in self.EPISODE_KEYS:
                metrics[f"imagination/{name}"] = float(joined.mean()) if joined.numel() else math.nan
            elif name.endswith(("_terminations", "_time_outs")) or name == "time_outs":
                metrics[f"imagination/{name}"] = float(joined.sum())
            else:
                metrics[f"imagination/{name}"] = float(joined.mean()) if joined.numel() else math.nan
        raw, penalty = metrics.get("imagination/episode_raw_return"), metrics.get("imagination/episode_penalty")
        if raw is not None and penalty is not None:
            metrics["imagination/episode_return"] = raw - penalty
        return metrics


def describe_run(config: MopoConfig, env: ImaginationEnv, world_model_path: Path) -> dict[str, Any]:
    """What every artifact of the run records: λ, the uncertainty kind, the world model, config and provenance."""
    return {
        "kind": "mopo_policy",
        "penalty_lambda": config.imagination.penalty_lambda,
        "penalty": env.describe()["penalty"],
        "uncertainty": config.imagination.uncertainty,
        "world_model": str(world_model_path),
        "config": to_dict(config),
        "imagination_env": env.describe(),
        "budget": experience_budget(config, env),
        "provenance": provenance(to_dict(config), seed=config.seed),
    }


def experience_budget(config: MopoConfig, env: ImaginationEnv) -> dict[str, int]:
    """The imagined env-steps the run trains on beside the real env-steps the behaviour policy had: every
    transition of the dataset was one step of the collection's PPO (each segment's last row is a state only)."""
    dataset = env.windows.dataset
    return {
        "imagined_env_steps": config.iterations * config.imagination.num_envs * config.num_steps_per_env,
        "imagined_env_steps_per_iteration": config.imagination.num_envs * config.num_steps_per_env,
        "behaviour_env_steps": int(dataset.segment_lengths.sum()) - len(dataset.segment_lengths),
    }


def _check_resumable(saved: dict[str, Any], config: MopoConfig, path: Path) -> None:
    saved = upgrade(MopoConfig, saved)  # a run saved before a key was renamed (e.g. ppo.schedule) still resumes
    changed = [key for key in changed_keys(saved, to_dict(config), RESUMABLE_CHANGES) if key != "imagination.device"]
    if changed:
        raise ConfigError(
            f"{path}: cannot resume, the config differs in {changed}; use the same config or another run_dir"
        )


def train_policy(
    config: MopoConfig, progress: ProgressCallback | None = None, profiler: IterationProfiler | None = None
) -> dict[str, Any]:
    """Trains a MOPO-PPO policy (module docstring); resumes from ``run_dir/checkpoint.pt`` when present.

    Args:
        config: The run.
        progress: Called with a dict after every PPO iteration (``iteration``, ``total``, ``imagination/*``,
            ``policy/*``) and after every simulator evaluation (``sim/*``).
        profiler: Times every iteration's parts (:mod:`mopo.policy.iteration_timing`: the imagined env behind its
            timed wrapper, the algorithm its timed subclass; ``benchmarks/ppo_iteration.py``); None times nothing.

    Returns:
        Summary: ``run_dir``, ``iterations``, ``checkpoint``, ``exports``, ``penalty_lambda``, ``uncertainty``,
        ``last_imagination`` and ``last_sim`` metrics, and ``selection`` (:func:`mopo.policy.selection.hindsight`'s
        record of the exported candidate, None when ``selection_starts`` is 0).

    Raises:
        ConfigError: On an empty or missing world model, or a run folder that cannot be resumed.
        UnsafeFileError: If the world model or the run's checkpoint refers to code or objects other than tensors and
            plain data (nothing of it ran).
        FileExistsError: If ``run_dir`` holds a checkpoint and ``resume`` is false.
        FolderLockedError: If another process trains into ``run_dir``.
        NonFiniteTrainingError: If PPO's losses or parameters become non-finite (the last checkpoint is kept).
    """
    run_dir, checkpoint = _check_run_dir(config)
    with FolderLock(run_dir, "train-policy"):  # one run per folder, from its first write to the export
        return _train_policy_locked(config, run_dir, checkpoint, progress, profiler)


def _train_policy_locked(
    config: MopoConfig,
    run_dir: Path,
    checkpoint: Path,
    progress: ProgressCallback | None,
    profiler: IterationProfiler | None,
) -> dict[str, Any]:
    device = resolve_device(config.device)
    previous = _read_checkpoint(checkpoint, config, device)  # before anything is built: a refused file stops at once
    world_model = load_world_model(config.world_model, device)
    if config.torch_threads > 0:
        torch.set_num_threads(config.torch_threads)
    seed_everything(config.seed)
    task = make_task(world_model.meta.task)
    data = load_imagination_data(world_model, device, config.data_path or None)
    imagination = imagination_config(config, device)
    windows = data.train if imagination.start_split == "train" else data.val
    penalty = resolve_penalty(imagination, world_model, data.train)  # whatever split the starts come from
    env = ImaginationEnv(imagination, world_model, task, windows, data.state_bounds, penalty)
    stats_env = RolloutStatsVecEnv(env)
    description = describe_run(config, env, world_model.path)
    rsl_dir = run_dir / "rsl_rl" if config.tensorboard else None

    runner_env = stats_env if profiler is None else profiler.wrap_env(stats_env)
    with _console(rsl_dir):
        train_cfg = runner_config(config, algorithm=MOPO_PPO if profiler is None else profiler.algorithm)
        runner = MopoRunner(runner_env, train_cfg, log_dir=str(rsl_dir) if rsl_dir else None, device=str(device))
    if profiler is not None:
        profiler.attach(runner)
    completed, saved_state = _resume(runner, env, previous, config)
    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_json(run_dir / "run.json", description)
    drop_rows_after(run_dir / "metrics.jsonl", completed)
    drop_candidates_after(run_dir, completed)
    _drop_sim_reports_after(run_dir, completed)

    evaluator, scorer = _evaluators(config, imagination, world_model, data, task)
    evaluate = functools.partial(_evaluate, evaluator, scorer, run_dir, config.imagination.penalty_lambda)
    saved = {key: description[key] for key in ("penalty_lambda", "penalty", "uncertainty", "world_model", "config")}
    with MetricLogger.to_folder(run_dir, tensorboard=config.tensorboard) as logger, _console(rsl_dir):
        hooks = RunnerHooks(
            logger=logger,
            rollout_metrics=stats_env.pop,
            evaluate=evaluate if evaluator is not None or scorer is not None else None,
            eval_interval=config.sim_eval_interval,
            checkpoint=checkpoint,
            checkpoint_infos={"mopo": saved},
            resume_state=functools.partial(_resume_state, env),
            progress=progress,
        )
        if saved_state is not None:  # last: whatever was built since (evaluators, loggers) drew nothing from it
            _continue_from(env, saved_state)
        random_lengths = config.init_at_random_ep_len and saved_state is None  # the episodes' lengths were saved
        summary = runner.train(config.iterations, hooks, init_at_random_ep_len=random_lengths)
    for closing in (evaluator, scorer):
        if closing is not None:
            closing.close()

    runner.require_finite(f"{run_dir / 'exported'} not written")  # never a NaN policy file
    exports, selection = _export_selected(runner, run_dir, _export_metadata(description, summary.iterations, task))
    return {
        "run_dir": str(run_dir),
        "iterations": summary.iterations,
        "checkpoint": str(checkpoint),
        "exports": exports,
        "penalty_lambda": description["penalty_lambda"],
        "penalty": description["penalty"],
        "uncertainty": description["uncertainty"],
        "last_imagination": summary.last_iteration,
        "last_sim": summary.last_evaluation,
        "selection": selection,
    }


def _check_run_dir(config: MopoConfig) -> tuple[Path, Path]:
    """``run_dir`` and its checkpoint path, after checking the world model is given and a resume is allowed."""
    if not config.world_model:
        raise ConfigError("train-policy: world_model is empty; pass world_model=<mopo train-wm run or checkpoint.pt>")
    run_dir = Path(config.run_dir)
    checkpoint = run_dir / "checkpoint.pt"
    if checkpoint.exists() and not config.resume:
        raise FileExistsError(f"{run_dir} already holds a policy run; pass resume=true or choose another run_dir")
    return run_dir, checkpoint


def _console(rsl_dir: Path | None) -> contextlib.AbstractContextManager[None]:
    """rsl-rl's console output goes to ``rsl_dir/rsl_rl.log`` (nowhere without TensorBoard)."""
    return rsl_rl_console(rsl_dir / "rsl_rl.log" if rsl_dir is not None else None)


def _read_checkpoint(checkpoint: Path, config: MopoConfig, device: torch.device) -> dict[str, Any] | None:
    """The run's checkpoint, read weights-only, when it exists and this config may resume it; None when it does not
    exist.

    Raises:
        UnsafeFileError: If it refers to code or objects other than tensors and plain data (nothing of it ran).
        ConfigError: If it is unreadable, not a ``train-policy`` checkpoint, or its config differs
            (:data:`RESUMABLE_CHANGES`).
    """
    if not checkpoint.exists():
        return None
    previous = load_weights_only(checkpoint, "train-policy checkpoint", "mopo train-policy", device)
    infos = (previous.get("infos") if isinstance(previous, dict) else None) or {}
    if "completed_iterations" not in infos:
        raise ConfigError(f"{checkpoint}: not a mopo train-policy checkpoint (no completed_iterations)")
    _check_resumable(infos["mopo"]["config"], config, checkpoint)
    return previous


def _resume(
    runner: MopoRunner, env: ImaginationEnv, previous: dict[str, Any] | None, config: MopoConfig
) -> tuple[int, dict[str, Any] | None]:
    """Restores ``previous`` (:func:`_read_checkpoint`) into ``runner``; returns iterations done (0 without a
    checkpoint) and the run state to continue from (:func:`_resume_state`, restored by :func:`_continue_from`).

    A checkpoint without that state (an earlier version's) or written on another device gives None, and the
    imagined env restarts from fresh histories drawn with ``seed + iterations done`` (module docstring).
    """
    if previous is None:
        return 0, None
    state = runner.resume(previous).get("resume")
    if state is not None and state["device"] == str(env.device):
        return runner.iterations_done, state
    env.reseed(config.seed + runner.iterations_done)
    env.reset()
    return runner.iterations_done, None


def _resume_state(env: ImaginationEnv) -> dict[str, Any]:
    """What each checkpoint carries for an exact resume (module docstring): the imagined envs and every global
    generator, as tensors and plain data."""
    return {"device": str(env.device), "imagination": env.state_dict(), "generators": global_generator_states()}


def _continue_from(env: ImaginationEnv, state: dict[str, Any]) -> None:
    """Puts the imagined envs and the global generators back as :func:`_resume_state` recorded them."""
    env.load_state_dict(state["imagination"])
    restore_global_generator_states(state["generators"])


def _evaluators(
    config: MopoConfig, imagination: ImaginationConfig, world_model: LoadedWorldModel, data: ImaginationData, task: Task
) -> tuple[SimEvaluator | None, CandidateScorer | None]:
    """The simulator evaluator (held-out ``val`` starts) and the candidates' offline scorer (``train`` starts)."""
    evaluator, scorer = None, None
    if config.sim_eval_starts > 0:
        eval_config = SimEvalConfig(config.sim_eval_starts, config.sim_eval_horizon, "val", config.seed)
        evaluator = SimEvaluator.from_world_model(eval_config, imagination, world_model, data, task)
    if config.selection_starts > 0:
        score_config = SimEvalConfig(config.selection_starts, config.sim_eval_horizon, "train", config.seed)
        scorer = CandidateScorer(score_config, imagination, world_model, data, task)
    return evaluator, scorer


def _evaluate(
    evaluator: SimEvaluator | None,
    scorer: CandidateScorer | None,
    run_dir: Path,
    penalty_lambda: float,
    runner: OnPolicyRunner,
    iteration: int,
) -> dict[str, float]:
    """At an evaluation point: saves the policy as a scored candidate (``selection/*``), then evaluates it in the
    simulator (``sim_eval/iteration_NNNNNN.json``, ``sim/*``); returns the metrics of both."""
    actor = runner.alg.get_policy()
    policy = actor.as_jit().eval()
    metrics: dict[str, float] = {}
    if scorer is not None:
        score = scorer.score(policy)
        save_candidate(run_dir, iteration, actor, score)
        metrics.update({f"selection/offline_{key}": value for key, value in score.items()})
    if evaluator is not None:
        result = evaluator.evaluate(policy)
        result.provenance = {"penalty_lambda": penalty_lambda, "iteration": iteration}
        atomic_write_json(run_dir / "sim_eval" / f"iteration_{iteration:06d}.json", result.to_dict())
        metrics.update(result.metrics("sim/"))
    return metrics


def _export_selected(
    runner: OnPolicyRunner, run_dir: Path, metadata: dict[str, Any]
) -> tuple[dict[str, str], dict[str, Any] | None]:
    """Exports the offline-selected candidate (the last policy without candidates) and writes ``selection.json``.

    Returns:
        The export paths and the selection record (None without candidates).
    """
    actor = runner.alg.get_policy()
    selected = select(run_dir)
    if selected.record is None:
        return export_policy(actor, run_dir / "exported", {**metadata, "selected_iteration": None}), None
    atomic_write_json(run_dir / "selection.json", selected.record)
    last = {name: tensor.detach().clone() for name, tensor in actor.state_dict().items()}
    actor.load_state_dict(selected.actor_state_dict)
    try:
        iteration = selected.record["selected_iteration"]
        exports = export_policy(actor, run_dir / "exported", {**metadata, "selected_iteration": iteration})
    finally:
        actor.load_state_dict(last)  # the runner keeps its last weights
    return exports, selected.record


def _drop_sim_reports_after(run_dir: Path, iteration: int) -> None:
    """Removes simulator reports past ``iteration``: the resumed run redoes them, and with another
    ``sim_eval_interval`` a killed run's later reports would otherwise stay beside the new ones."""
    for path in (run_dir / "sim_eval").glob("iteration_*.json"):
        if int(path.stem.removeprefix("iteration_")) > iteration:
            path.unlink()


def _export_metadata(description: dict[str, Any], iterations: int, task: Task) -> dict[str, Any]:
    """What the exported policy files record about the run (``exported/policy.json``)."""
    return {
        **{key: description[key] for key in ("kind", "penalty_lambda", "penalty", "uncertainty", "world_model")},
        "iterations": iterations,
        "task": task.name,
        "observation_dim": task.observation_dim,
        "action_dim": task.action_dim,
        "config": description["config"],
        "versions": description["provenance"]["versions"],
    }
