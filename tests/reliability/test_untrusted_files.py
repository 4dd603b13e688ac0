"""Files from elsewhere run no code: every command that reads a checkpoint reads it as tensors and plain data only.

A file written with ``torch.save`` that, unpickled, calls ``Path.touch(marker)`` (a stand-in for ``os.system``) is put
where a command reads a checkpoint; the command, run through the real CLI entry, must end with one line naming the
file, raise :class:`~worldmodel.base.errors.UnsafeFileError` under ``--debug``, and the marker must not exist. The files
today's writers make load weights-only (round trip), so does a world-model checkpoint as earlier versions wrote it
(old key names, fewer entries), and a file holding another type (a numpy scalar) is refused with what to do.
"""

from __future__ import annotations

import pickle
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from envs.collection.collect import CollectConfig, collect
from mopo.cli.main import main
from mopo.experiments.cells import CellsFailedError
from mopo.policy.selection import candidate_path
from tests.mopo.test_train import TINY_WM, tiny_overrides
from tests.worldmodel.test_trainer import TINY, write_linear_dataset
from worldmodel.base.config import parse_overrides
from worldmodel.base.errors import ConfigError, UnsafeFileError
from worldmodel.base.safe_load import load_weights_only
from worldmodel.run.checkpoint import CHECKPOINT_FORMAT, load_world_model

UNSAFE = "holds code or objects other than tensors and plain data"


class CodeRunning:
    """Unpickles into the call ``Path.touch(marker)``: what any callable (``os.system``) could be."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple:
        return (Path.touch, (self.marker,))


def write_code_running(path: Path, marker: Path, state: dict | None = None) -> Path:
    """``state`` (default: a bare dict of this package's checkpoint format) with a :class:`CodeRunning` in it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({**(state or {"format": CHECKPOINT_FORMAT}), "payload": CodeRunning(marker)}, path)
    return path


def test_the_payload_runs_when_unpickled(tmp_path: Path) -> None:
    """What the commands are spared: plain unpickling makes the call."""
    pickle.loads(pickle.dumps(CodeRunning(tmp_path / "ran")))
    assert (tmp_path / "ran").exists()


@dataclass
class Files:
    """The inputs, built once per module (tiny sizes)."""

    data: Path  # the linear dataset (4 states, 2 actions)
    wm: Path  # a tiny world model trained on it
    variant: Path  # a train-wm config on it (compare, calibrate)
    ant_collect: Path  # a tiny Ant collection (ppo_final.pt, dataset/)
    ant_wm: Path  # a tiny world model on it
    policy: Path  # a finished train-policy run on it, with selection candidates
    policy_overrides: list[str]  # that run's overrides, less run_dir


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> Files:
    root = tmp_path_factory.mktemp("untrusted")
    data = write_linear_dataset(root / "linear", segments=16, length=96)
    adaptive = ["truncation.mode=adaptive", "truncation.threshold=0.5"]  # a resolved threshold, a calibration
    assert main(["train-wm", f"data.path={data}", f"run_dir={root / 'wm'}", *TINY, *adaptive]) == 0
    variant = root / "fixed32.yaml"
    quick = ["truncation.iterations=5", "truncation.warmup_single_iterations=1", "truncation.warmup_full_iterations=1"]
    variant.write_text(yaml.safe_dump(parse_overrides([f"data.path={data}", *TINY, *quick])))

    config = CollectConfig(num_envs=4, iterations=2, num_steps_per_env=64, max_segment_length=48, tensorboard=False)
    collected = collect(config, root / "collect")
    ant_wm = root / "ant_wm"
    assert main(["train-wm", f"data.path={collected['dataset']}", f"run_dir={ant_wm}", *TINY_WM]) == 0
    run = tiny_overrides(ant_wm, root / "policy", "selection_starts=2", "sim_eval_starts=0", "tensorboard=false")
    overrides = [item for item in run if not item.startswith("run_dir=")]
    assert main(["train-policy", *overrides, f"run_dir={root / 'policy'}"]) == 0
    return Files(data, root / "wm", variant, root / "collect", ant_wm, root / "policy", overrides)


@dataclass(frozen=True)
class Case:
    """A command that reads a checkpoint: ``setup(files, out)`` returns its argv and where it reads the checkpoint
    (the file, or the folder of its ``checkpoint.pt``); ``error`` is what ``--debug`` raises."""

    setup: Callable[[Files, Path], tuple[list[str], Path]]
    error: type[BaseException] = UnsafeFileError


def _copy(folder: Path, out: Path, name: str) -> Path:
    return Path(shutil.copytree(folder, out / name))


CASES: dict[str, Case] = {
    "eval_wm": Case(lambda f, out: (["eval-wm", f"runs=[{out / 'wm'}]", f"out={out / 'eval'}"], out / "wm")),
    "train_policy_world_model": Case(
        lambda f, out: (["train-policy", f"world_model={out / 'wm'}", f"run_dir={out / 'p'}", "device=cpu"], out / "wm")
    ),
    "train_policy_resume": Case(
        lambda f, out: (["train-policy", f"world_model={f.wm}", f"run_dir={out / 'p'}", "device=cpu"], out / "p")
    ),
    "train_wm_resume": Case(
        lambda f, out: (["train-wm", f"data.path={f.data}", f"run_dir={out / 'wm'}", *TINY], out / "wm")
    ),
    "evaluate_world_model": Case(
        lambda f, out: (
            ["evaluate", f"policy={f.policy}", f"world_model={out / 'wm'}", f"out={out / 'e.json'}", "device=cpu"],
            out / "wm",
        )
    ),
    "film": Case(lambda f, out: (["film", f"world_model={out / 'wm'}", f"out={out / 'f.png'}"], out / "wm")),
    "sweep": Case(
        lambda f, out: (
            ["sweep", f"world_model={out / 'wm'}", f"sweep_dir={out / 'sweep'}", "seeds=1", "lambdas=[1]"],
            out / "wm",
        ),
        error=CellsFailedError,  # each cell's UnsafeFileError, named in the one line
    ),
    "compare_existing_cell": Case(
        lambda f, out: (
            ["compare", f"variants=[{f.variant}]", "seeds=1", f"out={out / 'compare'}"],
            out / "compare" / "fixed32_seed0",
        ),
        error=CellsFailedError,
    ),
    "calibrate_existing_run": Case(
        lambda f, out: (
            ["calibrate", f"train_config={f.variant}", f"run_dir={out / 'cal'}", f"output={out / 't.yaml'}", "seeds=1"],
            out / "cal" / "seed_0",
        )
    ),
    "selection_candidate": Case(
        lambda f, out: (
            ["train-policy", *f.policy_overrides, f"run_dir={_copy(f.policy, out, 'p')}"],
            candidate_path(out / "p", 3),
        )
    ),
}


@pytest.mark.parametrize(("name", "case"), [pytest.param(name, case, id=name) for name, case in CASES.items()])
def test_a_code_running_file_is_refused_in_one_line_and_runs_nothing(
    name: str, case: Case, files: Files, tmp_path: Path, capsys
) -> None:
    out, marker = tmp_path / "out", tmp_path / "ran"
    argv, planted = case.setup(files, out)
    if planted.suffix != ".pt":
        planted = planted / "checkpoint.pt"
    write_code_running(planted, marker)
    code = main(argv)
    lines = capsys.readouterr().err.splitlines()
    errors = [line for line in lines if line.startswith("mopo")]  # sweeps and comparisons also report progress
    assert code == 2 and errors == lines[-1:], lines
    assert str(planted) in errors[0] and UNSAFE in errors[0], errors[0]
    with pytest.raises(case.error):
        main(["--debug", *argv])
    assert not marker.exists()


def test_a_code_running_file_given_as_the_policy_is_refused_unrun(files: Files, tmp_path: Path, capsys) -> None:
    """A file that is not TorchScript is read as a collection's PPO checkpoint (the behaviour policy), weights-only:
    the pickle is refused as holding code, and nothing of it runs."""
    policy = write_code_running(tmp_path / "policy.pt", tmp_path / "ran")
    argv = ["evaluate", f"policy={policy}", f"world_model={files.ant_wm}", f"out={tmp_path / 'e.json'}"]
    assert main(argv) == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and str(policy) in lines[0] and "holds code or objects" in lines[0], lines
    assert not (tmp_path / "ran").exists()


def test_the_files_todays_writers_make_load_weights_only(files: Files) -> None:
    wm = load_weights_only(files.wm / "checkpoint.pt", "world-model checkpoint", "mopo train-wm")
    assert wm["format"] == CHECKPOINT_FORMAT and wm["resolved_schedule"]["threshold"] == 0.5
    assert load_world_model(files.wm).config["truncation"]["mode"] == "adaptive"
    policy = load_weights_only(files.policy / "checkpoint.pt", "train-policy checkpoint", "mopo train-policy")
    assert policy["infos"]["completed_iterations"] == 3 and policy["infos"]["mopo"]["penalty"]["u_ref"] > 0
    candidate = load_weights_only(candidate_path(files.policy, 3), "policy candidate", "mopo train-policy")
    assert candidate["iteration"] == 3 and set(candidate["actor_state_dict"]) == set(policy["actor_state_dict"])
    collected = load_weights_only(files.ant_collect / "ppo_final.pt", "collection checkpoint", "mopo collect")
    assert collected["infos"]["collect_config"]["num_envs"] == 4


def test_a_checkpoint_as_earlier_versions_wrote_it_loads(files: Files, tmp_path: Path) -> None:
    """Earlier versions wrote the same plain types, under the key names before the ``schedule`` -> ``truncation``
    rename and without ``data_counts`` and ``resolved_schedule``."""
    state = torch.load(files.wm / "checkpoint.pt", weights_only=True)
    del state["data_counts"], state["resolved_schedule"]
    state["config"] = {("schedule" if key == "truncation" else key): value for key, value in state["config"].items()}
    torch.save(state, tmp_path / "checkpoint.pt")
    loaded = load_world_model(tmp_path)
    assert loaded.config["truncation"]["mode"] == "adaptive" and "schedule" not in loaded.config


def test_a_file_holding_another_type_is_refused_with_what_to_do(files: Files, tmp_path: Path, capsys) -> None:
    state = torch.load(files.wm / "checkpoint.pt", weights_only=True)
    state["counters"]["elapsed_seconds"] = np.float64(state["counters"]["elapsed_seconds"])  # not a Python float
    (tmp_path / "wm").mkdir()
    torch.save(state, tmp_path / "wm" / "checkpoint.pt")
    assert main(["eval-wm", f"runs=[{tmp_path / 'wm'}]", f"out={tmp_path / 'eval'}"]) == 2
    line = capsys.readouterr().err.strip()
    assert str(tmp_path / "wm" / "checkpoint.pt") in line and UNSAFE in line and "numpy" in line, line
    assert line.endswith("use a file that mopo-wm wrote, or re-create it with mopo train-wm"), line
    with pytest.raises(ConfigError):
        load_world_model(tmp_path / "wm")
