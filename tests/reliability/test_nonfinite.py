"""Non-finite training stops with the iteration and the term named, before anything of it is written."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch

from mopo.cli.main import main
from tests.worldmodel.test_trainer import tiny_config
from worldmodel.base.errors import ConfigError, NonFiniteTrainingError
from worldmodel.base.metrics import read_jsonl
from worldmodel.run.checkpoint import load_world_model
from worldmodel.training.trainer import Trainer


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ("optim.lr=.inf", "optim.lr"),
        ("optim.weight_decay=inf", "optim.weight_decay"),
        ("optim.grad_clip=nan", "optim.grad_clip"),
        ("loss.termination_weight=nan", "loss.termination_weight"),
    ],
)
def test_nonfinite_config_values_are_refused(linear_data: Path, tmp_path: Path, override: str, key: str) -> None:
    with pytest.raises(ConfigError, match=rf"{key} must be a finite number"):
        tiny_config(linear_data, tmp_path / "run", override)


def diverge(trainer: Trainer, cause: str) -> None:
    """Makes the next optimizer step non-finite the way a bad value that got past the config would."""
    if cause == "termination_weight":
        trainer.config.loss.termination_weight = math.nan  # past the config's check, as a loaded value could be
    else:
        trainer.optimizer.param_groups[0][cause] = math.inf


@pytest.mark.parametrize(
    ("cause", "first_term"),
    [
        ("lr", "world_model/loss_state"),
        ("weight_decay", "world_model/loss_state"),
        ("termination_weight", "world_model/loss_termination (weight nan) from minibatch 1"),
    ],
)
def test_divergence_stops_naming_iteration_and_term(
    linear_data: Path, tmp_path: Path, cause: str, first_term: str
) -> None:
    run = tmp_path / "run"
    warmup = ("truncation.warmup_single_iterations=2", "truncation.warmup_full_iterations=0")  # fits 2 iterations
    Trainer(tiny_config(linear_data, run, "truncation.iterations=2", *warmup)).fit()  # checkpoint at iteration 2
    good = torch.load(run / "checkpoint.pt", weights_only=True)["model"]
    trainer = Trainer(tiny_config(linear_data, run, *warmup))
    assert trainer.resume_if_possible() and trainer.iteration == 2
    diverge(trainer, cause)
    with pytest.raises(NonFiniteTrainingError, match=r"diverged at iteration 3: non-finite ") as raised:
        trainer.fit()
    message = str(raised.value)
    # the earliest non-finite term is named first; with lr or weight decay the first step's loss was still finite,
    # so the state loss of the second minibatch is the first to fail
    assert message.split("non-finite ", 1)[1].startswith(first_term), message
    assert "non-finite parameters" in message and "last good checkpoint" in message and "\n" not in message
    kept = torch.load(run / "checkpoint.pt", weights_only=True)
    assert kept["iteration"] == 2
    for name, value in good.items():
        assert torch.equal(kept["model"][name], value)
    assert [row["step"] for row in read_jsonl(run / "metrics.jsonl")] == [1, 2]  # the bad iteration is not logged
    with pytest.raises(NonFiniteTrainingError, match="not written"):
        trainer.save_checkpoint(run / "checkpoint.pt")
    assert torch.load(run / "checkpoint.pt", weights_only=True)["iteration"] == 2


def test_a_nan_world_model_is_refused_before_policy_training(
    linear_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    one = ("truncation.iterations=1", "truncation.warmup_single_iterations=1", "truncation.warmup_full_iterations=0")
    trainer = Trainer(tiny_config(linear_data, tmp_path / "wm", *one))
    state = trainer.state_dict()
    state["model"] = {
        name: torch.full_like(value, math.nan) if value.is_floating_point() else value
        for name, value in state["model"].items()
    }
    torch.save(state, tmp_path / "nan.pt")  # what the trainer itself now refuses to write
    with pytest.raises(ConfigError, match=r"nan\.pt: the world model's weights .* are NaN or infinite"):
        load_world_model(tmp_path / "nan.pt")
    code = main(["train-policy", f"world_model={tmp_path / 'nan.pt'}", f"run_dir={tmp_path / 'policy'}", "device=cpu"])
    error = capsys.readouterr().err.strip()
    assert code == 2 and error.startswith("mopo train-policy: error: ") and "NaN or infinite" in error
    assert "\n" not in error
