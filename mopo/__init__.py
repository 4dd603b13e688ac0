"""MOPO-PPO: PPO policies trained inside a world model with an uncertainty penalty, evaluated in MuJoCo.

The public API (the rooms' modules stay importable but are not promised)::

    from mopo import ImaginationVectorEnv, evaluate_policy, imagination_env, load_evaluate_config

    env = imagination_env("runs/wm/anymal_adaptive_quick", num_envs=256, penalty_lambda=1.0)  # rsl-rl VecEnv
    gym_env = ImaginationVectorEnv(env)                              # the same env as a gymnasium VectorEnv
    report = evaluate_policy(load_evaluate_config(overrides=["policy=runs/mopo/anymal_quick"]))

Rooms, lowest first: ``imagination``, ``evaluation``, ``policy``, ``diagnostics``, ``reports``, ``experiments``,
``cli`` (each ``__init__`` says what lives there and what it may import); the API sits just under ``cli``, which is
built on it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from worldmodel.base.exports import lazy_exports

if TYPE_CHECKING:
    from mopo.evaluation.sim_evaluator import SimEvalConfig, SimEvaluator
    from mopo.imagination.config import ImaginationConfig
    from mopo.imagination.env import ImaginationEnv
    from mopo.imagination.factory import imagination_env, make_imagination_env
    from mopo.imagination.gym_adapter import ImaginationSingleEnv, ImaginationVectorEnv
    from mopo.policy.evaluate import EvaluateConfig, evaluate_policy, load_evaluate_config
    from mopo.policy.mopo_config import MopoConfig
    from mopo.policy.train import train_policy

_EXPORTS = {
    "ImaginationConfig": "mopo.imagination.config",
    "ImaginationEnv": "mopo.imagination.env",
    "imagination_env": "mopo.imagination.factory",
    "make_imagination_env": "mopo.imagination.factory",
    "ImaginationVectorEnv": "mopo.imagination.gym_adapter",
    "ImaginationSingleEnv": "mopo.imagination.gym_adapter",
    "SimEvalConfig": "mopo.evaluation.sim_evaluator",
    "SimEvaluator": "mopo.evaluation.sim_evaluator",
    "MopoConfig": "mopo.policy.mopo_config",
    "train_policy": "mopo.policy.train",
    "EvaluateConfig": "mopo.policy.evaluate",
    "evaluate_policy": "mopo.policy.evaluate",
    "load_evaluate_config": "mopo.policy.evaluate",
}
__all__ = [
    "EvaluateConfig",
    "ImaginationConfig",
    "ImaginationEnv",
    "ImaginationSingleEnv",
    "ImaginationVectorEnv",
    "MopoConfig",
    "SimEvalConfig",
    "SimEvaluator",
    "evaluate_policy",
    "imagination_env",
    "load_evaluate_config",
    "make_imagination_env",
    "train_policy",
]
__getattr__ = lazy_exports(__name__, globals(), _EXPORTS)
