"""``MopoConfig``: a MOPO-PPO run's settings (``mopo train-policy``), and what a resumed run may change."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import torch

from envs.collection.ppo import ActorConfig, CriticConfig, PPOConfig
from mopo.imagination.config import ImaginationConfig
from worldmodel.base.config import replace
from worldmodel.base.errors import ConfigError
from worldmodel.base.ranges import bounded, check_ranges


@dataclass
class MopoConfig:
    """A MOPO-PPO run (``mopo train-policy``); ``lambda=`` is an alias of ``imagination.penalty_lambda``."""

    ALIASES: ClassVar[dict[str, str]] = {"lambda": "imagination.penalty_lambda"}
    """Top-level aliases :func:`worldmodel.base.config.load_config` maps to their keys."""

    world_model: str = ""
    """World-model run folder or ``checkpoint.pt`` (from ``mopo train-wm``); required."""
    data_path: str = ""
    """The dataset folder, when it moved since world-model training; empty uses the recorded one."""
    imagination: ImaginationConfig = field(default_factory=ImaginationConfig)
    """The imagined environment (λ, uncertainty kind, N, episode length, ...); its ``seed`` and ``device`` are replaced
    by this config's."""
    iterations: int = bounded(1000, low=1)
    """PPO iterations in total (a resumed run stops at the same total)."""
    num_steps_per_env: int = bounded(24, low=1)
    """Rollout length per imagined env per PPO iteration."""
    ppo: PPOConfig = field(default_factory=PPOConfig)
    """PPO hyperparameters (shared with ``mopo collect``)."""
    actor: ActorConfig = field(default_factory=ActorConfig)
    """Policy network."""
    critic: CriticConfig = field(default_factory=CriticConfig)
    """Value network."""
    init_at_random_ep_len: bool = True
    """Start the first imagined episodes at random time steps (decorrelates time-outs); first chunk only."""
    sim_eval_interval: int = bounded(50, low=1)
    """K: evaluate in the simulator and write a checkpoint every K iterations (and at the end)."""
    sim_eval_starts: int = bounded(32, low=0)
    """Start states of each simulator evaluation (held-out histories); 0 disables the evaluations."""
    sim_eval_horizon: int = bounded(160, low=1)
    """Steps of each evaluation rollout (at most the simulator's time-out); also the selection's horizon."""
    selection_starts: int = bounded(32, low=0)
    """Training-split start states of each candidate's offline score (:mod:`mopo.policy.selection`); 0 saves no
    candidates and exports the last policy."""
    seed: int = bounded(0, low=0)
    """Seeds every generator (torch, NumPy, the imagination's draws, the evaluation starts)."""
    device: str = "auto"
    """Device of PPO and the world model (``auto``, ``cpu``, ``cuda[:i]``); the simulator runs on the CPU."""
    run_dir: str = "runs/mopo/ant"
    """Output folder (:mod:`mopo.policy.train` lists its files)."""
    resume: bool = True
    """Continue from ``run_dir/checkpoint.pt`` when it exists; false refuses a folder that holds one."""
    tensorboard: bool = True
    """Write TensorBoard events (ours in ``run_dir``, rsl-rl's in ``run_dir/rsl_rl``)."""
    torch_threads: int = bounded(0, low=0)
    """CPU threads for torch during the run; 0 keeps torch's default."""

    def __post_init__(self) -> None:
        check_ranges(self)
        if self.imagination.num_envs * self.num_steps_per_env < self.ppo.num_mini_batches:
            raise ConfigError(
                f"MopoConfig: imagination.num_envs * num_steps_per_env = "
                f"{self.imagination.num_envs * self.num_steps_per_env} is smaller than ppo.num_mini_batches = "
                f"{self.ppo.num_mini_batches}; raise the rollout size"
            )


RESUMABLE_CHANGES = ("iterations", "run_dir", "device", "resume", "tensorboard", "torch_threads", "sim_eval_")
"""Config keys that may differ between a checkpoint and the run resuming it (prefixes)."""


def imagination_config(config: MopoConfig, device: torch.device) -> ImaginationConfig:
    """The imagined env's effective config: this run's seed and device (derived here, once)."""
    return replace(config.imagination, seed=config.seed, device=str(device))
