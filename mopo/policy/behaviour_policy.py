"""The behaviour policy's actor, from a collection's rsl-rl PPO checkpoint, as a deterministic policy.

``mopo collect`` (:mod:`envs.collection.collect`) saves rsl-rl ``OnPolicyRunner`` checkpoints: ``ppo_final.pt`` in its
output folder, whose ``infos["collect_config"]`` is the collection's config, and, with TensorBoard on, rsl-rl's own
``ppo/model_<iteration>.pt`` (no infos: the config is then read from the collection's ``dataset/meta.json``, whose
provenance records it). :func:`load_behaviour_actor` rebuilds the actor exactly as that collection's runner built
it (rsl-rl's ``MLPModel`` from :func:`envs.collection.ppo.runner_config` of the recorded config) and loads its weights
with :func:`worldmodel.base.safe_load.load_weights_only` (tensors and plain data only, never pickled code).

:func:`load_behaviour_policy` returns the actor's deterministic form, rsl-rl's ``as_jit`` module (the one an
exported offline policy is made of, :func:`mopo.policy.policy_file.export_policy`): the empirical observation normalizer
with the statistics the collection ended with (when ``actor.obs_normalization`` is on), the MLP, then the mean
action. Its input is the one it had in the collection: the collection's env hands the actor
``task.policy_observation(state, context=...)`` (:class:`envs.sim.stepping.TaskVecEnv`), the function the evaluator and
the imagination build their observations with, so ``mopo evaluate`` runs it exactly as an offline policy.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import torch
from rsl_rl.models import MLPModel
from tensordict import TensorDict
from torch import nn

from envs.collection.collect import CollectConfig
from envs.collection.ppo import runner_config
from envs.tasks.task import make_task
from worldmodel.base.config import from_dict, upgrade
from worldmodel.base.errors import ConfigError
from worldmodel.base.safe_load import load_weights_only
from worldmodel.data.format import META_FILE, DatasetError, read_meta

EXPECTED = "pass a mopo collect's ppo_final.pt (or its ppo/model_<iteration>.pt) or a mopo train-policy export"
"""What a refused checkpoint's message tells the user to pass instead."""


def load_behaviour_actor(path: str | Path, device: torch.device | str = "cpu") -> tuple[MLPModel, dict[str, Any]]:
    """The actor of a collection's rsl-rl PPO checkpoint and a description of it (module docstring).

    Returns:
        The actor (``MLPModel`` in eval mode, on ``device``) and its metadata: ``kind`` (``behaviour_policy``),
        ``task``, ``observation_dim``, ``action_dim``, ``checkpoint``, ``iteration`` (rsl-rl's ``iter``),
        ``config_source`` (where the collect config was found), ``obs_normalization`` and ``actor`` (the actor
        block of the runner config).

    Raises:
        ConfigError: One line naming the file, if it cannot be read weights-only, is not an rsl-rl PPO
            checkpoint (no ``actor_state_dict``), records no collect config and has no collection around it, or
            holds weights that do not fit the actor its collect config describes.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"policy {path} does not exist; {EXPECTED}")
    checkpoint = load_weights_only(path, "policy", "mopo collect", map_location="cpu")
    if not isinstance(checkpoint, dict) or not isinstance(checkpoint.get("actor_state_dict"), dict):
        raise ConfigError(f"policy {path} is not an rsl-rl PPO checkpoint (it holds no actor_state_dict); {EXPECTED}")
    config, source = _collect_config(path, checkpoint.get("infos"))
    task = make_task(config.task)
    runner = runner_config(config)
    actor_config = runner["actor"]  # class_name is MLPModel: runner_config builds no other actor
    # a copy: rsl-rl 5.x pops class_name out of the distribution_cfg it is given
    settings = copy.deepcopy({key: value for key, value in actor_config.items() if key != "class_name"})
    observation = TensorDict({"policy": torch.zeros(1, task.observation_dim)}, batch_size=[1])
    actor = MLPModel(observation, runner["obs_groups"], "actor", task.action_dim, **settings)
    try:
        actor.load_state_dict(checkpoint["actor_state_dict"], strict=True)
    except RuntimeError as error:
        message = " ".join(str(error).split())[:200]
        raise ConfigError(
            f"policy {path}: its actor weights do not fit the {config.task!r} actor its collect config ({source}) "
            f"describes ({message}); {EXPECTED}"
        ) from error
    metadata = {
        "kind": "behaviour_policy",
        "task": task.name,
        "observation_dim": task.observation_dim,
        "action_dim": task.action_dim,
        "checkpoint": str(path),
        "iteration": checkpoint.get("iter"),
        "config_source": source,
        "obs_normalization": config.actor.obs_normalization,
        "actor": actor_config,
    }
    return actor.to(device).eval(), metadata


def load_behaviour_policy(path: str | Path, device: torch.device | str = "cpu") -> tuple[nn.Module, dict[str, Any]]:
    """The deterministic policy (observations (B, O) -> actions (B, A)) of :func:`load_behaviour_actor`'s actor:
    its ``as_jit`` module (normalizer, MLP, mean action), and the metadata (see the errors there)."""
    actor, metadata = load_behaviour_actor(path, device)
    return actor.as_jit().to(device).eval(), metadata


def _collect_config(path: Path, infos: Any) -> tuple[CollectConfig, str]:
    """The collect config of a checkpoint: its ``infos["collect_config"]`` (``ppo_final.pt``), else the provenance
    of the collection's ``dataset/meta.json`` (rsl-rl's ``ppo/model_<iteration>.pt`` records none)."""
    if isinstance(infos, dict) and isinstance(infos.get("collect_config"), dict):
        data, source = infos["collect_config"], f"{path} infos['collect_config']"
    else:
        metas = [folder / "dataset" / META_FILE for folder in (path.parent, path.parent.parent)]
        meta = next((file for file in metas if file.is_file()), None)
        if meta is None:
            raise ConfigError(
                f"policy {path} records no collect config (infos['collect_config']) and no collection's "
                f"dataset/{META_FILE} is beside it or one folder up; {EXPECTED}"
            )
        try:
            data = read_meta(meta.parent).provenance.get("config")
        except DatasetError as error:
            raise ConfigError(f"policy {path}: the collection's {meta} cannot be read ({error}); {EXPECTED}") from error
        if not isinstance(data, dict):
            raise ConfigError(f"policy {path}: {meta} records no collect config in its provenance; {EXPECTED}")
        source = f"{meta} provenance"
    config = from_dict(CollectConfig, upgrade(CollectConfig, data), f"policy {path}: collect config ({source})")
    return config, source
