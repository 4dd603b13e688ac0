"""PPO settings shared by every rsl-rl run of the project, and the ``OnPolicyRunner`` train config built from them.

``mopo collect`` (PPO in the simulator, :mod:`envs.collection.collect`) and ``mopo train-policy`` (PPO in imagination,
:mod:`mopo.policy.train`) configure rsl-rl through the same dataclasses: :class:`PPOConfig` (the algorithm),
:class:`ActorConfig` and :class:`CriticConfig` (the networks). :func:`runner_config` turns any run config with
those fields (:class:`PPORunConfig`) into rsl-rl's train-config dict; the format is the one rsl-rl-lib 5.x
introduced (``actor``/``critic`` blocks with a ``distribution_cfg``, ``obs_groups``), which 6.x reads unchanged.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Literal, Protocol

from worldmodel.base.config import to_dict
from worldmodel.base.ranges import bounded, check_ranges

Activation = Literal["elu", "selu", "relu", "lrelu", "tanh", "gelu", "swish", "mish"]


@dataclass
class PPOConfig:
    """rsl-rl PPO hyperparameters (``rsl_rl.algorithms.PPO``)."""

    RENAMED: ClassVar[dict[str, str]] = {"schedule": "learning_rate_schedule"}
    """Old keys refused with a hint and mapped in saved configs (:mod:`worldmodel.base.config`)."""

    num_learning_epochs: int = bounded(5, low=1)
    """Passes over each rollout per update."""
    num_mini_batches: int = bounded(4, low=1)
    """Mini-batches per pass; the batch is num_envs * num_steps_per_env transitions."""
    clip_param: float = bounded(0.2, low=0, open_low=True)
    """PPO ratio clip."""
    gamma: float = bounded(0.99, 0, 1, open_low=True)
    """Discount."""
    lam: float = bounded(0.95, 0, 1, open_low=True)
    """GAE lambda."""
    value_loss_coef: float = bounded(1.0, low=0)
    """Weight of the value loss."""
    entropy_coef: float = bounded(0.0, low=0)
    """Weight of the entropy bonus."""
    learning_rate: float = bounded(3e-4, low=0, open_low=True)
    """Initial Adam learning rate (adapted when learning_rate_schedule is adaptive)."""
    max_grad_norm: float = bounded(1.0, low=0, open_low=True)
    """Gradient-norm clip (> 0: a clip of 0 would zero every gradient)."""
    learning_rate_schedule: Literal["adaptive", "fixed"] = "adaptive"
    """adaptive: the learning rate is raised or lowered to keep the KL near desired_kl; fixed: constant (rsl-rl's
    ``schedule``; :func:`runner_config` maps it)."""
    desired_kl: float = bounded(0.01, low=0, open_low=True)
    """Target KL of the adaptive learning-rate schedule."""
    use_clipped_value_loss: bool = True
    """Clip the value update like the policy ratio."""

    def __post_init__(self) -> None:
        check_ranges(self, "ppo")


@dataclass
class ActorConfig:
    """Policy network (``rsl_rl.models.MLPModel`` with a Gaussian output)."""

    hidden_dims: list[int] = bounded([256, 256, 128], low=1, nonempty=True)
    """Hidden layer widths."""
    activation: Activation = "elu"
    """Hidden activation."""
    obs_normalization: bool = True
    """Running z-score of the observations inside the model."""
    init_std: float = bounded(1.0, low=0, open_low=True)
    """Initial action standard deviation (state-independent, learned)."""
    std_type: Literal["scalar", "log"] = "scalar"
    """Parameterisation of the learned standard deviation."""

    def __post_init__(self) -> None:
        check_ranges(self, "actor")


@dataclass
class CriticConfig:
    """Value network (``rsl_rl.models.MLPModel``)."""

    hidden_dims: list[int] = bounded([256, 256, 128], low=1, nonempty=True)
    """Hidden layer widths."""
    activation: Activation = "elu"
    """Hidden activation."""
    obs_normalization: bool = True
    """Running z-score of the observations inside the model."""

    def __post_init__(self) -> None:
        check_ranges(self, "critic")


class PPORunConfig(Protocol):
    """What :func:`runner_config` reads from a run config (``CollectConfig`` and ``MopoConfig`` have these fields)."""

    iterations: int
    num_steps_per_env: int
    ppo: PPOConfig
    actor: ActorConfig
    critic: CriticConfig


def runner_config(config: PPORunConfig, algorithm: str = "PPO") -> dict[str, Any]:
    """The ``OnPolicyRunner`` train config built from ``config``.

    Args:
        config: The run (iterations, rollout length, PPO and network settings).
        algorithm: rsl-rl's ``algorithm.class_name``: ``"PPO"`` or ``"module:Class"`` of a ``PPO`` subclass.

    Returns:
        A fresh dict (rsl-rl adds keys such as ``multi_gpu`` to it).
    """
    return {
        "num_steps_per_env": config.num_steps_per_env,
        "save_interval": config.iterations + 1,
        "check_for_nan": True,
        "obs_groups": {"actor": ["policy"], "critic": ["policy"]},
        "logger": "tensorboard",
        "algorithm": {"class_name": algorithm, **_rsl_rl_ppo(config.ppo), "rnd_cfg": None, "symmetry_cfg": None},
        "actor": {
            "class_name": "MLPModel",
            "hidden_dims": list(config.actor.hidden_dims),
            "activation": config.actor.activation,
            "obs_normalization": config.actor.obs_normalization,
            "distribution_cfg": {
                "class_name": "GaussianDistribution",
                "init_std": config.actor.init_std,
                "std_type": config.actor.std_type,
            },
        },
        "critic": {
            "class_name": "MLPModel",
            "hidden_dims": list(config.critic.hidden_dims),
            "activation": config.critic.activation,
            "obs_normalization": config.critic.obs_normalization,
        },
    }


def _rsl_rl_ppo(ppo: PPOConfig) -> dict[str, Any]:
    """PPO's keys as rsl-rl names them (``learning_rate_schedule`` is rsl-rl's ``schedule``)."""
    data = to_dict(ppo)
    data["schedule"] = data.pop("learning_rate_schedule")
    return data


@contextlib.contextmanager
def rsl_rl_console(log_file: Path | None) -> Iterator[None]:
    """rsl-rl prints its models and per-iteration tables: append them to ``log_file`` (or send them nowhere)."""
    if log_file is not None:
        log_file.parent.mkdir(parents=True, exist_ok=True)
    with (
        open(log_file if log_file is not None else os.devnull, "a") as target,
        contextlib.redirect_stdout(target),
    ):
        yield
