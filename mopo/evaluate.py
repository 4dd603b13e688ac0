"""``mopo evaluate``: an exported policy against a world model, in imagination and in the simulator.

``mopo evaluate policy=<run or policy.pt> world_model=<run or checkpoint.pt>`` loads the policy
(:func:`mopo.policy_file.load_policy`) and the world model, runs :class:`~mopo.sim_evaluator.SimEvaluator` from
``eval.num_starts`` held-out starts for ``eval.horizon`` steps (default 160, the imagination depth) and writes the
report (:class:`~mopo.backend_comparison.EvaluationResult`): imagined return with and without the penalty, the
simulated return, their gap, ``u``, episode lengths and end causes, per-step state RMSE, and the behaviour policy
that collected the data (:mod:`mopo.behaviour`).

A ``mopo train-policy`` run folder as ``policy`` also gives the defaults of ``world_model`` and ``imagination``
(what the run recorded), below the YAML files and overrides (:func:`load_evaluate_config`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

from envs.task import make_task
from mopo.backend_comparison import json_safe
from mopo.dynamics import WorldModelBackend, load_imagination_data
from mopo.imagination_config import ImaginationConfig
from mopo.policy_file import check_policy_fits, load_policy
from mopo.sim_evaluator import SimEvalConfig, SimEvaluator
from worldmodel.checkpoint import load_world_model
from worldmodel.config import ConfigFiles, load_config, replace, to_dict, upgrade
from worldmodel.errors import ConfigError
from worldmodel.io import atomic_write_json, provenance, resolve_device, seed_everything
from worldmodel.ranges import bounded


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
    ``episode_length`` come from ``eval``."""
    eval: SimEvalConfig = field(default_factory=SimEvalConfig)
    """Starts and horizon."""
    seed: int = bounded(0, low=0)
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
        imagination = upgrade(ImaginationConfig, run["config"]["imagination"])  # a run saved before a rename
        recorded = {"world_model": run["world_model"], "imagination": imagination}
    return load_config(EvaluateConfig, files, overrides, defaults=recorded)


def evaluate_policy(config: EvaluateConfig) -> dict[str, Any]:
    """Runs ``mopo evaluate``: loads the policy and world model, evaluates, writes the JSON (atomically).

    Returns:
        The report (:meth:`~mopo.backend_comparison.EvaluationResult.to_dict`) with ``out`` (its path).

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
    report["out"] = str(out)
    return report
