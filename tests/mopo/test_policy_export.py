"""The exported policy files: exactly three, usual permissions, and a failed export leaves the previous one whole."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest
import torch
from rsl_rl.models import MLPModel
from tensordict import TensorDict

from mopo.policy.policy_file import EXPORT_FILES, export_policy, load_policy

OBS_DIM, ACTION_DIM = 5, 3


def actor(seed: int) -> MLPModel:
    torch.manual_seed(seed)
    obs = TensorDict({"policy": torch.zeros(1, OBS_DIM)}, batch_size=[1])
    return MLPModel(obs, {"actor": ["policy"]}, "actor", ACTION_DIM, hidden_dims=[8])


def metadata(iterations: int) -> dict[str, object]:
    return {"observation_dim": OBS_DIM, "action_dim": ACTION_DIM, "iterations": iterations, "penalty_lambda": 0.5}


def contents(folder: Path) -> dict[str, bytes]:
    return {path.name: path.read_bytes() for path in folder.iterdir()}


def test_export_writes_three_plain_files(tmp_path: Path) -> None:
    paths = export_policy(actor(0), tmp_path, metadata(1))
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(EXPORT_FILES.values())  # no build leftovers
    assert {kind: Path(path).name for kind, path in paths.items()} == EXPORT_FILES
    umask = os.umask(0)
    os.umask(umask)
    for path in tmp_path.iterdir():  # readable by the other users of a machine, as a plain open would make them
        assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~umask
    policy, saved = load_policy(tmp_path / "policy.pt")
    assert saved["iterations"] == 1 and policy(torch.zeros(4, OBS_DIM)).shape == (4, ACTION_DIM)


def test_a_failed_onnx_export_leaves_the_previous_export_and_no_temporary_file(tmp_path: Path, monkeypatch) -> None:
    export_policy(actor(0), tmp_path, metadata(1))
    previous = contents(tmp_path)

    def failing_export(*args: object, **kwargs: object) -> None:  # what the exporter does on a model it cannot trace
        Path(str(args[2])).with_suffix(".onnx.data").write_bytes(b"partial weights")  # it may have written some
        raise RuntimeError("cannot export")

    monkeypatch.setattr(torch.onnx, "export", failing_export)
    with pytest.raises(RuntimeError, match="cannot export"):
        export_policy(actor(1), tmp_path, metadata(2))
    assert contents(tmp_path) == previous  # the old TorchScript file too: nothing is renamed before all are built
