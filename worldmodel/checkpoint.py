"""World-model checkpoints: self-contained files that load into a ready model anywhere.

A checkpoint holds the weights, the model config, the normalizer, the full training config, the dataset
metadata (task, dims, state layout), the adaptive threshold T with where it came from (``threshold``, a
:class:`~worldmodel.thresholds.ResolvedThreshold`: anchor@k or conformal with its alpha and n), the iteration, the
optimizer and RNG states and the counters, so
that training resumes exactly and downstream code (imagination, evaluation) needs nothing else. All of it is tensors
and plain data, read weights-only (:mod:`worldmodel.safe_load`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from worldmodel.config import from_dict, upgrade
from worldmodel.dataset_format import DatasetMeta
from worldmodel.errors import ConfigError, name_some, nonfinite_parameters
from worldmodel.model import ModelConfig, WorldModel
from worldmodel.normalizer import Normalizer
from worldmodel.safe_load import load_weights_only
from worldmodel.train_config import TrainConfig

CHECKPOINT_FORMAT = 2


def load_checkpoint(path: str | Path, device: torch.device | str = "cpu") -> dict[str, Any]:
    """Reads a world-model checkpoint, as tensors and plain data only (:func:`~worldmodel.safe_load.load_weights_only`),
    with a clear error for a missing, unreadable or unsafe file.

    Its training config comes back in today's key names (:func:`worldmodel.config.upgrade`), whatever version of
    the package wrote it.

    Raises:
        UnsafeFileError: If the file refers to code or objects other than tensors and plain data (nothing of it ran).
        ConfigError: If it is missing, unreadable or not a world-model checkpoint of this package.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"world-model checkpoint {path} does not exist; train one with mopo train-wm")
    state = load_weights_only(path, "world-model checkpoint", "mopo train-wm", device)
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise ConfigError(f"{path}: not a world-model checkpoint of this package (format {CHECKPOINT_FORMAT})")
    return {**state, "config": upgrade(TrainConfig, state["config"])}


@dataclass
class LoadedWorldModel:
    """A trained world model with what is needed to use it.

    Attributes:
        model: The network, in eval mode, on the requested device.
        normalizer: z-scoring of states and actions fitted on the training segments.
        meta: Dataset metadata (task, dims, named state layout).
        config: The training config as plain data.
        path: Where it was loaded from.
        resolved_schedule: The training schedule with its adaptive threshold T filled in (the checkpoint's
            ``resolved_schedule``), or None when the checkpoint has none.
        threshold: The adaptive threshold and where it came from (:meth:`ResolvedThreshold.to_dict`: value, rule,
            file, anchor, alpha, n, coverage), or None (not adaptive, or a checkpoint written before it was recorded).
        reference: The reference uncertainty stored when training ended
            (:func:`worldmodel.reference.measure_reference`'s record), or None for a checkpoint written before it
            existed or mid-run (:func:`worldmodel.reference.reference_uncertainty` then measures it).
    """

    model: WorldModel
    normalizer: Normalizer
    meta: DatasetMeta
    config: dict[str, Any]
    path: Path
    resolved_schedule: dict[str, Any] | None = None
    threshold: dict[str, Any] | None = None
    reference: dict[str, Any] | None = None


def load_world_model(path: str | Path, device: torch.device | str = "cpu") -> LoadedWorldModel:
    """Loads a checkpoint (a file, or a run folder holding ``checkpoint.pt``) into a ready model.

    Raises:
        ConfigError: If the file is missing, unreadable or unsafe (:func:`load_checkpoint`), the weights do not fit
            their config, or a weight is NaN or infinite (a diverged training run: imagination on it would be NaN from
            the first step).
    """
    path = Path(path)
    if path.is_dir():
        path = path / "checkpoint.pt"
    state = load_checkpoint(path, device)
    meta_data = dict(state["dataset_meta"])
    meta_data["layout"] = {name: tuple(span) for name, span in meta_data["layout"].items()}
    meta = DatasetMeta(**meta_data)
    model_config = from_dict(ModelConfig, state["model_config"], f"{path}: model_config")
    model = WorldModel(model_config, meta.state_dim, meta.action_dim, meta.contact_dim, meta.has_termination)
    try:
        model.load_state_dict(state["model"])
    except RuntimeError as error:
        raise ConfigError(f"{path}: the weights do not fit the model config stored with them ({error})") from error
    nonfinite = nonfinite_parameters(model)
    if nonfinite:
        raise ConfigError(
            f"{path}: the world model's weights {name_some(nonfinite)} are NaN or infinite (its training diverged); "
            "retrain it with mopo train-wm (e.g. a lower optim.lr)"
        )
    model.to(device).eval()
    normalizer = Normalizer.from_state_dict(state["normalizer"]).to(device)
    schedule, threshold = state.get("resolved_schedule"), state.get("threshold")
    reference = state.get("reference_uncertainty")
    return LoadedWorldModel(model, normalizer, meta, state["config"], path, schedule, threshold, reference)


def check_checkpoint_fits(state: dict[str, Any], meta, where: str) -> None:
    """Raises a clear error when a checkpoint was made for another dataset layout.

    Raises:
        ConfigError: On a different task, state/action dims or state layout.
    """
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT or "dataset_meta" not in state:
        raise ConfigError(f"{where}: not a world-model checkpoint of this package (format {CHECKPOINT_FORMAT})")
    saved = state["dataset_meta"]
    for key in ("task", "state_dim", "action_dim", "contact_dim", "has_termination"):
        if saved[key] != getattr(meta, key):
            raise ConfigError(
                f"{where}: made for {key}={saved[key]!r} but the dataset has {key}={getattr(meta, key)!r}; "
                "use a checkpoint trained on this task's data"
            )
    saved_layout = {name: tuple(span) for name, span in saved["layout"].items()}
    layout = {name: tuple(span) for name, span in meta.layout.items()}
    if saved_layout != layout:
        raise ConfigError(f"{where}: state layout {saved_layout} differs from the dataset's {layout}")
