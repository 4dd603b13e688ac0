"""PPO settings shared by every rsl-rl run of the project, and the ``OnPolicyRunner`` train config built from them.

``mopo collect`` (PPO in the simulator, :mod:`envs.collect`) and ``mopo train-policy`` (PPO in imagination,
:mod:`mopo.train`) configure rsl-rl through the same dataclasses: :class:`PPOConfig` (the algorithm),
:class:`ActorConfig` and :class:`CriticConfig` (the networks). :func:`runner_config` turns any run config with
those fields (:class:`PPORunConfig`) into rsl-rl's train-config dict; the format is the one rsl-rl-lib 5.x
introduced (``actor``/``critic`` blocks with a ``distribution_cfg``, ``obs_groups``), which 6.x reads unchanged.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Protocol

from worldmodel.config import to_dict

Activation = Literal["elu", "selu", "relu", "lrelu", "tanh", "gelu", "swish", "mish"]


@dataclass
class PPOConfig:
    """rsl-rl PPO hyperparameters (``rsl_rl.algorithms.PPO``)."""

    num_learning_epochs: int = 5
    """Passes over each rollout per update."""
    num_mini_batches: int = 4
    """Mini-batches per pass; the batch is num_envs * num_steps_per_env transitions."""
    clip_param: float = 0.2
    """PPO ratio clip."""
    gamma: float = 0.99
    """Discount."""
    lam: float = 0.95
    """GAE lambda."""
    value_loss_coef: float = 1.0
    """Weight of the value loss."""
    entropy_coef: float = 0.0
    """Weight of the entropy bonus."""
    learning_rate: float = 3e-4
    """Initial Adam learning rate (adapted when schedule is adaptive)."""
    max_grad_norm: float = 1.0
    """Gradient-norm clip."""
    schedule: Literal["adaptive", "fixed"] = "adaptive"
    """Learning-rate schedule: adaptive keeps the KL near desired_kl."""
    desired_kl: float = 0.01
    """Target KL of the adaptive schedule."""
    use_clipped_value_loss: bool = True
    """Clip the value update like the policy ratio."""


@dataclass
class ActorConfig:
    """Policy network (``rsl_rl.models.MLPModel`` with a Gaussian output)."""

    hidden_dims: list[int] = field(default_factory=lambda: [256, 256, 128])
    """Hidden layer widths."""
    activation: Activation = "elu"
    """Hidden activation."""
    obs_normalization: bool = True
    """Running z-score of the observations inside the model."""
    init_std: float = 1.0
    """Initial action standard deviation (state-independent, learned)."""
    std_type: Literal["scalar", "log"] = "scalar"
    """Parameterisation of the learned standard deviation."""


@dataclass
class CriticConfig:
    """Value network (``rsl_rl.models.MLPModel``)."""

    hidden_dims: list[int] = field(default_factory=lambda: [256, 256, 128])
    """Hidden layer widths."""
    activation: Activation = "elu"
    """Hidden activation."""
    obs_normalization: bool = True
    """Running z-score of the observations inside the model."""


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
        "algorithm": {"class_name": algorithm, **to_dict(config.ppo), "rnd_cfg": None, "symmetry_cfg": None},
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
