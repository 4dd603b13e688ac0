"""The exported policy files: written by ``mopo train-policy`` (``exported/``), read by ``mopo evaluate``.

``policy.pt`` is TorchScript, ``policy.onnx`` ONNX with a dynamic batch dimension; both map observations (B, O)
to deterministic actions (B, A) and carry the run's metadata (λ, uncertainty kind, world model, iterations, ...),
which ``policy.json`` repeats in plain JSON.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import onnx
import torch
from rsl_rl.models import MLPModel

from envs.tasks.task import Task
from mopo.policy.rsl_compat import onnx_module
from worldmodel.base.errors import ConfigError
from worldmodel.base.io import EXPORT_BUILD_PREFIX, atomic_write_json

POLICY_METADATA = "mopo.json"
"""Name of the metadata entry stored inside exported TorchScript policies (``_extra_files``)."""

EXPORT_FILES = {"jit": "policy.pt", "onnx": "policy.onnx", "metadata": "policy.json"}
"""The files of an export by kind, as :func:`export_policy` returns their paths."""


def export_policy(actor: MLPModel, folder: Path, metadata: dict[str, Any]) -> dict[str, str]:
    """TorchScript and ONNX (dynamic batch) exports of the deterministic policy, with ``metadata`` in both.

    The TorchScript file is rsl-rl's ``as_jit`` module (what ``runner.export_policy_to_jit`` writes) saved with
    ``metadata`` as an extra file; the ONNX file is rsl-rl's ``as_onnx`` module exported with a symbolic batch
    dimension and ``metadata`` in its ``metadata_props``. Both map observations (B, O) to actions (B, A).

    All three files are built in a temporary folder inside ``folder`` and renamed into place only when all are
    written, so a failed export leaves the previous one whole and no temporary file behind.

    Returns:
        Paths: ``jit``, ``onnx``, ``metadata``.
    """
    folder.mkdir(parents=True, exist_ok=True)
    text = json.dumps(metadata, default=str)
    with tempfile.TemporaryDirectory(prefix=EXPORT_BUILD_PREFIX, dir=folder) as build_dir:
        build = Path(build_dir)
        scripted = torch.jit.script(actor.as_jit().to("cpu").eval())
        scripted.save(str(build / "policy.pt"), _extra_files={POLICY_METADATA: text})
        _export_onnx(actor, build, metadata, text)
        atomic_write_json(build / "policy.json", metadata)
        paths = {kind: folder / name for kind, name in EXPORT_FILES.items()}
        for path in paths.values():
            os.replace(build / path.name, path)
    return {kind: str(path) for kind, path in paths.items()}


def _export_onnx(actor: MLPModel, build: Path, metadata: dict[str, Any], text: str) -> None:
    """Writes ``build/policy.onnx`` as one self-contained file (torch's exporter puts the weights in a ``.data``
    file beside its own output, ``build/exporter.onnx``, which stays in ``build``)."""
    onnx_model = onnx_module(actor).to("cpu").eval()
    exported = build / "exporter.onnx"
    torch.onnx.export(
        onnx_model,
        (torch.zeros(2, onnx_model.input_size),),
        str(exported),
        input_names=onnx_model.input_names,
        output_names=onnx_model.output_names,
        dynamic_shapes=({0: torch.export.Dim("batch")},),
        opset_version=18,
        dynamo=True,
        verbose=False,
    )
    model = onnx.load(str(exported))
    for key in ("penalty_lambda", "uncertainty", "world_model"):
        model.metadata_props.add(key=key, value=str(metadata.get(key)))
    model.metadata_props.add(key=POLICY_METADATA, value=text)
    onnx.save(model, str(build / "policy.onnx"))


def load_policy(path: str | Path, device: torch.device | str = "cpu") -> tuple[torch.jit.ScriptModule, dict]:
    """A TorchScript policy exported by ``mopo train-policy`` and its metadata, from a file or a run folder.

    Its task is checked where the task is known (:func:`check_policy_fits`, once the world model is loaded).

    Raises:
        ConfigError: One line naming the file, if it is missing, unreadable (truncated, random bytes) or a
            TorchScript file without the metadata of this package's export.
    """
    path = Path(path)
    if path.is_dir():
        path = path / "exported" / "policy.pt"
    if not path.is_file():
        raise ConfigError(
            f"policy {path} does not exist; pass exported/policy.pt or a run folder of a finished mopo train-policy"
        )
    extra = {POLICY_METADATA: ""}
    try:
        module = torch.jit.load(str(path), map_location=device, _extra_files=extra)
    except Exception as error:  # torch raises several types for a file that is not TorchScript
        message = " ".join(str(error).split())[:200]
        raise ConfigError(f"policy {path} cannot be read as TorchScript ({message}); it may be truncated") from error
    metadata = _read_metadata(path, extra[POLICY_METADATA])
    module.eval()
    return module, metadata


def _read_metadata(path: Path, text: str) -> dict[str, Any]:
    """The metadata a policy file carries (:func:`export_policy`), checked to hold its dimensions."""
    try:
        metadata = json.loads(text) if text else None
    except json.JSONDecodeError:
        metadata = None
    dims_ok = isinstance(metadata, dict) and all(
        isinstance(metadata.get(key), int) for key in ("observation_dim", "action_dim")
    )
    if not dims_ok:
        raise ConfigError(
            f"policy {path} is a TorchScript file without the metadata of a mopo train-policy export "
            f"({POLICY_METADATA}: observation and action dims); pass exported/policy.pt of a mopo train-policy run"
        )
    return metadata


def check_policy_fits(metadata: dict[str, Any], task: Task, path: str | Path) -> None:
    """Refuses a policy exported for another task: its recorded observation and action dims (and task name, where
    the metadata records one) must be the task's.

    Raises:
        ConfigError: Naming the file, the task and both dimensions.
    """
    recorded = (metadata.get("task", task.name), metadata["observation_dim"], metadata["action_dim"])
    if recorded != (task.name, task.observation_dim, task.action_dim):
        raise ConfigError(
            f"policy {path} was exported for observations of {recorded[1]} and actions of {recorded[2]} "
            f"(task {recorded[0]!r}) but task {task.name!r} has {task.observation_dim} and {task.action_dim}; "
            "pass a policy trained on this task"
        )
