"""``mopo evaluate``: an exported policy against a world model, in imagination and in the simulator.

``mopo evaluate policy=<run or policy.pt> world_model=<run or checkpoint.pt>`` loads the policy
(:func:`load_evaluated_policy`: an exported offline policy, or a collection's rsl-rl PPO checkpoint, the behaviour
policy, :mod:`mopo.policy.behaviour_policy`) and the world model, runs
:class:`~mopo.evaluation.sim_evaluator.SimEvaluator` from ``eval.num_starts`` held-out starts for ``eval.horizon`` steps
(default 160, the imagination depth) and writes the report
(:class:`~mopo.evaluation.backend_comparison.EvaluationResult`): imagined return with and without the penalty, the
simulated return, their gap, ``u``, episode lengths and end causes, per-step state RMSE, and the behaviour policy that
collected the data (:mod:`mopo.evaluation.behaviour`). The JSON is ``evaluation.json``; ``evaluation.md`` beside it is
the short table of :func:`evaluation_table`.

A ``mopo train-policy`` run folder as ``policy`` also gives the defaults of ``world_model`` and ``imagination``
(what the run recorded), below the YAML files and overrides (:func:`load_evaluate_config`).
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import torch

from envs.tasks.task import make_task
from mopo.evaluation.backend_comparison import json_safe
from mopo.evaluation.backends import WorldModelBackend
from mopo.evaluation.sim_evaluator import SimEvalConfig, SimEvaluator
from mopo.imagination.config import ImaginationConfig
from mopo.imagination.data import load_imagination_data
from mopo.policy.behaviour_policy import load_behaviour_policy
from mopo.policy.policy_file import check_policy_fits, load_policy
from worldmodel.base.config import ConfigFiles, load_config, replace, to_dict, upgrade
from worldmodel.base.errors import ConfigError
from worldmodel.base.io import atomic_write_json, atomic_write_text, provenance, resolve_device, seed_everything
from worldmodel.base.ranges import bounded
from worldmodel.run.checkpoint import load_world_model


@dataclass
class EvaluateConfig:
    """``mopo evaluate policy=<run or policy.pt> [world_model=...] [lambda=...] [eval.horizon=160 ...]``."""

    ALIASES: ClassVar[dict[str, str]] = {"lambda": "imagination.penalty_lambda"}
    """Top-level aliases :func:`worldmodel.base.config.load_config` maps to their keys."""

    policy: str = ""
    """A TorchScript policy (``exported/policy.pt``), a ``mopo train-policy`` run folder (its export is used, and
    its world model and imagination settings are the defaults of this config), or a collection's rsl-rl PPO
    checkpoint (``ppo_final.pt``, ``ppo/model_<iteration>.pt``: the behaviour policy; pass ``world_model``)."""
    world_model: str = ""
    """World-model run folder or checkpoint; empty takes the one the policy run was trained in."""
    data_path: str = ""
    """The dataset folder, when it moved since world-model training; empty uses the recorded one."""
    imagination: ImaginationConfig = field(default_factory=ImaginationConfig)
    """The imagination side (λ, uncertainty kind, prediction, termination, history); ``num_envs`` and
    ``episode_length`` come from ``eval``."""
    eval: SimEvalConfig = field(default_factory=SimEvalConfig)
    """Starts and horizon."""
    seed: int = bounded(0, low=0)
    """Seeds torch / NumPy; the starts and the imagination draws use ``eval.seed`` / ``imagination.seed``."""
    device: str = "auto"
    """Device of the policy and the world model (``auto``, ``cpu``, ``cuda[:i]``); the simulator runs on the CPU."""
    out: str = ""
    """Result JSON; empty writes ``evaluation.json`` in the policy run folder (or beside the policy file). The table
    goes beside it, with the suffix ``.md``."""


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
        run = load_evaluated_policy(policy)[1] or None  # an exported policy.pt carries its run's description
    recorded = None
    if run is not None and "world_model" in run:
        imagination = upgrade(ImaginationConfig, run["config"]["imagination"])  # a run saved before a rename
        recorded = {"world_model": run["world_model"], "imagination": imagination}
    return load_config(EvaluateConfig, files, overrides, defaults=recorded)


def evaluate_policy(config: EvaluateConfig) -> dict[str, Any]:
    """Runs ``mopo evaluate``: loads the policy and world model, evaluates, writes the JSON (atomically).

    Returns:
        The report (:meth:`~mopo.evaluation.backend_comparison.EvaluationResult.to_dict`) with ``out`` (its path).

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
    policy, metadata = load_evaluated_policy(config.policy, device)
    world_model = load_world_model(config.world_model, device)
    check_policy_fits(metadata, make_task(world_model.meta.task), config.policy)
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
        report["imagined"]["episode_ends"] = json_safe(evaluator.imagination.env.episode_summary())
    policy_path = Path(config.policy)
    out = Path(config.out) if config.out else (policy_path if policy_path.is_dir() else policy_path.parent)
    if not config.out:
        out = out / "evaluation.json"
    atomic_write_json(out, report)
    atomic_write_text(out.with_suffix(".md"), evaluation_table(report))
    report["out"] = str(out)
    return report


def load_evaluated_policy(path: str | Path, device: torch.device | str = "cpu") -> tuple[torch.nn.Module, dict]:
    """The deterministic policy ``mopo evaluate`` runs and its metadata: a ``mopo train-policy`` export (a run folder
    or its TorchScript ``policy.pt``, :func:`~mopo.policy.policy_file.load_policy`) or any other file as a collection's
    rsl-rl PPO checkpoint (:func:`~mopo.policy.behaviour_policy.load_behaviour_policy`); each refuses what it cannot
    read.
    """
    path = Path(path)
    if path.is_file() and not _is_torchscript(path):
        return load_behaviour_policy(path, device)
    return load_policy(path, device)


def _is_torchscript(path: Path) -> bool:
    """A TorchScript archive holds its modules' ``code/``; ``torch.save``'s archives (rsl-rl checkpoints) do not."""
    if not zipfile.is_zipfile(path):
        return False
    with zipfile.ZipFile(path) as archive:
        return any("/code/" in name for name in archive.namelist())


def evaluation_table(report: dict[str, Any]) -> str:
    """The short Markdown table of an evaluation report: imagined and simulated return (with the penalty on the
    imagined side), their gap, episode lengths, terminations and reward per step, the gap split by reward term,
    then the data's own continuation of the behaviour policy from the same starts."""
    setup, imagined, simulated = report["setup"], report["imagined"], report["simulated"]
    kind = (setup.get("policy_metadata") or {}).get("kind", "policy")
    columns = ("return_mean", "penalized_return_mean", "episode_length_mean", "terminated_fraction", "reward_per_step")
    rows = {
        side: [values.get(key) for key in columns]
        for side, values in (("imagined", imagined), ("simulated", simulated))
    }
    lines = [
        f"Policy `{setup['policy']}` ({kind}): {setup['num_starts']} held-out starts, "
        f"{setup['eval']['horizon']} steps, λ = {setup['penalty_lambda']:g}, world model `{setup['world_model']}`.",
        "",
        "| side | return | return − λ·u | episode length | terminated | reward per step |",
        "|---|---|---|---|---|---|",
        *[f"| {side} | {' | '.join(table_number(value) for value in values)} |" for side, values in rows.items()],
        "",
        f"Gap imagined − simulated: {table_number(report['gap']['return'])} "
        f"(with the penalty {table_number(report['gap']['penalized_return'])}).",
    ]
    lines += _term_table(report)
    at_starts = (report.get("behaviour") or {}).get("at_starts") or {}
    if at_starts.get("return_at_starts") is not None:
        lines.append(
            f"The data's behaviour policy from these starts: return {table_number(at_starts['return_at_starts'])} "
            f"({at_starts['complete_starts']} of {at_starts['starts']} starts complete)."
        )
    return "\n".join([*lines, ""])


def _term_table(report: dict[str, Any]) -> list[str]:
    """The return of each reward term on both sides and its gap, largest gap first: which part of the reward the
    world model over-predicts for this policy (the gaps sum to the return gap); nothing for a report without terms."""
    gaps = report["gap"].get("by_term") or {}
    if not gaps:
        return []
    imagined, simulated = report["imagined"]["term_returns"], report["simulated"]["term_returns"]
    order = sorted(gaps, key=lambda name: -abs(gaps[name] or 0.0))
    return [
        "",
        "| reward term | imagined | simulated | imagined − simulated |",
        "|---|---|---|---|",
        *[
            f"| {name} | {table_number(imagined[name])} | {table_number(simulated[name])} "
            f"| {table_number(gaps[name])} |"
            for name in order
        ],
    ]


def table_number(value: float | None) -> str:
    """A Markdown table cell of a number: three significant digits, or a dash for a missing (non-finite) value (the
    simulated side has no penalized return)."""
    return "—" if value is None else f"{value:.3g}"
