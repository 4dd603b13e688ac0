"""A corpus of bad inputs through the real CLI entry point: each ends with a non-zero exit, ONE line on stderr (no
traceback) that names the field or the file, and, run again with ``--debug``, raises the expected class.

Configs (out-of-range numbers, NaN/inf, wrong types, unknown and renamed keys), command-line arguments, and
corrupted, truncated or foreign files (world-model checkpoint, policy, dataset of another task or dimension). The
figures of RELIABILITY.md count its cases.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import torch

from mopo.cli.main import main
from tests.worldmodel.test_trainer import TINY, write_linear_dataset
from worldmodel.base.errors import ConfigError
from worldmodel.base.io import provenance
from worldmodel.data.format import DatasetError, DatasetMeta
from worldmodel.data.writer import DatasetWriter


@dataclass
class Files:
    """The inputs of the corpus, built once per module (tiny sizes)."""

    root: Path
    data: Path  # the linear dataset (4 states, 2 actions)
    run: Path  # a tiny world model trained on it (2 iterations)


def write_dataset(path: Path, task: str, state_dim: int) -> Path:
    """Four segments of noise with the given task name and state dimension (2 actions)."""
    rng = np.random.default_rng(0)
    layout = {"position": (0, state_dim // 2), "velocity": (state_dim // 2, state_dim)}
    meta = DatasetMeta(task=task, state_dim=state_dim, action_dim=2, layout=layout, provenance=provenance({}, 0))
    with DatasetWriter(path, meta) as writer:
        for _ in range(4):
            writer.append_segment(rng.normal(size=(96, state_dim)), rng.uniform(-1, 1, (96, 2)))
    return path


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> Files:
    root = tmp_path_factory.mktemp("bad_inputs")
    data = write_linear_dataset(root / "linear", segments=16, length=96)
    run = root / "wm"
    quick = ["truncation.iterations=2", "truncation.warmup_single_iterations=1", "truncation.warmup_full_iterations=1"]
    assert main(["train-wm", f"data.path={data}", f"run_dir={run}", *TINY, *quick]) == 0
    write_dataset(root / "wider", "linear", 6)  # the world model's task, another state dimension
    write_dataset(root / "ant_named", "ant", 4)  # says Ant, has the linear system's dimensions
    (root / "random.pt").write_bytes(np.random.default_rng(0).bytes(4096))
    (root / "text.pt").write_text(json.dumps({"not": "a checkpoint"}))
    checkpoint = (run / "checkpoint.pt").read_bytes()
    (root / "truncated.pt").write_bytes(checkpoint[: len(checkpoint) // 2])
    torch.save({"weights": torch.zeros(3)}, root / "foreign_dict.pt")  # a torch file of someone else
    torch.jit.save(torch.jit.script(torch.nn.Linear(4, 2)), root / "foreign_policy.pt")  # TorchScript, not ours
    jit = (root / "foreign_policy.pt").read_bytes()
    (root / "truncated_policy.pt").write_bytes(jit[: len(jit) // 2])
    (root / "bad.yaml").write_text("optim: {lr: [unclosed\n")
    (root / "list.yaml").write_text("- 1\n- 2\n")
    (root / "empty_dir").mkdir()
    torn = shutil.copytree(data, root / "torn_meta")
    (torn / "meta.json").write_text((torn / "meta.json").read_text()[:40])
    short = shutil.copytree(data, root / "short_states")
    states = next(short.glob("states*"))
    states.write_bytes(states.read_bytes()[:100])
    np.savez(root / "no_keys.npz", something=np.zeros(3))
    return Files(root, data, run)


@dataclass(frozen=True)
class Case:
    """One bad input: the argv (``{data}``, ``{run}``, ``{root}``, ``{out}`` filled in), what the line must name,
    the class ``--debug`` raises (None: an argument error, which argparse reports itself)."""

    argv: str
    names: tuple[str, ...]
    error: type[BaseException] | None = ConfigError


WM = "train-wm data.path={data} run_dir={out} " + " ".join(TINY)
POLICY = "train-policy world_model={run} run_dir={out} device=cpu"
EVALUATE = "evaluate world_model={run} out={out}/evaluation.json device=cpu"
CASES: dict[str, Case] = {
    # world-model training config: numbers out of range, non-finite, wrong types
    "lr_inf": Case(WM + " optim.lr=.inf", ("optim.lr",)),
    "lr_nan": Case(WM + " optim.lr=nan", ("optim.lr",)),
    "lr_negative": Case(WM + " optim.lr=-1", ("optim.lr",)),
    "lr_text": Case(WM + " optim.lr=fast", ("optim.lr",)),
    "weight_decay_inf": Case(WM + " optim.weight_decay=inf", ("optim.weight_decay",)),
    "grad_clip_nan": Case(WM + " optim.grad_clip=nan", ("optim.grad_clip",)),
    "termination_weight_nan": Case(WM + " loss.termination_weight=nan", ("loss.termination_weight",)),
    "batch_size_zero": Case(WM + " optim.batch_size=0", ("optim.batch_size",)),
    "batch_size_fraction": Case(WM + " optim.batch_size=2.5", ("optim.batch_size",)),
    "hidden_size_list": Case(WM + " model.hidden_size=[16]", ("model.hidden_size",)),
    "mode_unknown": Case(WM + " truncation.mode=sometimes", ("truncation.mode", "fixed")),
    "iterations_zero": Case(WM + " truncation.iterations=0", ("truncation", "iterations")),
    "checkpoint_interval_zero": Case(WM + " log.checkpoint_interval=0", ("log.checkpoint_interval",)),
    "eval_interval_zero": Case(WM + " log.eval_interval=0", ("log.eval_interval",)),
    "val_fraction_above_one": Case(WM + " data.val_fraction=1.5", ("data.val_fraction",)),
    "warmup_longer_than_run": Case(WM + " truncation.warmup_single_iterations=20", ("warmup",)),
    # keys
    "unknown_key": Case(WM + " optimm.lr=0.1", ("optimm",)),
    "unknown_nested_key": Case(WM + " optim.lrr=0.1", ("optim", "lrr")),
    "renamed_key": Case(WM + " schedule.mode=fixed", ("schedule", "truncation")),
    "override_without_value": Case(WM + " optim.lr", ("optim.lr",)),
    # config files
    "config_missing": Case(WM + " --config {root}/missing.yaml", ("missing.yaml",)),
    "config_bad_yaml": Case(WM + " --config {root}/bad.yaml", ("bad.yaml",)),
    "config_not_a_mapping": Case(WM + " --config {root}/list.yaml", ("list.yaml",)),
    # datasets: missing, not one, damaged, of another task or dimension
    "dataset_missing": Case("train-wm data.path={root}/nowhere run_dir={out}", ("nowhere",), DatasetError),
    "dataset_empty_folder": Case("train-wm data.path={root}/empty_dir run_dir={out}", ("empty_dir",), DatasetError),
    "dataset_torn_meta": Case("train-wm data.path={root}/torn_meta run_dir={out}", ("torn_meta",), DatasetError),
    "dataset_short_states": Case(WM.replace("{data}", "{root}/short_states"), ("short_states",), DatasetError),
    "dataset_of_another_task": Case(WM.replace("{data}", "{root}/ant_named"), ("ant_named", "ant"), DatasetError),
    "eval_dataset_of_another_dim": Case("eval-wm runs=[{run}] data_path={root}/wider out={out}", ("wider",)),
    "resume_on_another_dim": Case(
        WM.replace("{data}", "{root}/wider").replace("{out}", "{run}"), ("checkpoint.pt", "state_dim=6")
    ),
    "export_damaged_dataset": Case(
        "export-dataset dataset={root}/torn_meta path={out}/x.npz", ("torn_meta",), DatasetError
    ),
    "import_random_file": Case(
        "import-dataset format=npz path={root}/random.pt task=ant out={out}/d", ("random.pt",), DatasetError
    ),
    "import_missing_keys": Case(
        "import-dataset format=npz path={root}/no_keys.npz task=ant out={out}/d", ("no_keys.npz",), DatasetError
    ),
    "import_unknown_format": Case("import-dataset format=csv path={root}/x.csv out={out}/d", ("format", "csv")),
    "import_unknown_task": Case("import-dataset path={root}/no_keys.npz task=walker out={out}/d", ("task", "walker")),
    # world-model checkpoints given to train-policy
    "checkpoint_missing": Case(POLICY.replace("{run}", "{root}/none.pt"), ("none.pt",)),
    "checkpoint_random_bytes": Case(POLICY.replace("{run}", "{root}/random.pt"), ("random.pt",)),
    "checkpoint_text": Case(POLICY.replace("{run}", "{root}/text.pt"), ("text.pt",)),
    "checkpoint_truncated": Case(POLICY.replace("{run}", "{root}/truncated.pt"), ("truncated.pt",)),
    "checkpoint_foreign_dict": Case(POLICY.replace("{run}", "{root}/foreign_dict.pt"), ("foreign_dict.pt",)),
    "checkpoint_empty_folder": Case(POLICY.replace("{run}", "{root}/empty_dir"), ("empty_dir",)),
    # PPO config
    "gamma_above_one": Case(POLICY + " ppo.gamma=2", ("ppo.gamma",)),
    "clip_param_nan": Case(POLICY + " ppo.clip_param=nan", ("ppo.clip_param",)),
    "hidden_dims_zero": Case(POLICY + " actor.hidden_dims=[0]", ("actor.hidden_dims",)),
    "init_std_negative": Case(POLICY + " actor.init_std=-1", ("actor.init_std",)),
    "lambda_negative": Case(POLICY + " lambda=-1", ("lambda",)),
    "imagination_envs_zero": Case(POLICY + " imagination.num_envs=0", ("imagination.num_envs",)),
    # policies given to evaluate
    "policy_missing": Case(EVALUATE + " policy={root}/none_policy.pt", ("none_policy.pt",)),
    "policy_random_bytes": Case(EVALUATE + " policy={root}/random.pt", ("random.pt",)),
    "policy_truncated": Case(EVALUATE + " policy={root}/truncated_policy.pt", ("truncated_policy.pt",)),
    "policy_foreign": Case(EVALUATE + " policy={root}/foreign_policy.pt", ("foreign_policy.pt",)),
    "policy_not_rsl_rl": Case(EVALUATE + " policy={root}/foreign_dict.pt", ("foreign_dict.pt", "rsl-rl")),
    # reward replay
    "replay_nothing": Case("reward-replay out={out}/r.json", ("dataset", "world_model")),
    "replay_steps_descending": Case("reward-replay dataset={data} steps=[8,1]", ("steps", "ascending")),
    "replay_without_rewards": Case(
        "reward-replay dataset={data} out={out}/r.json", ("linear", "no rewards"), DatasetError
    ),
    # sweep, compare, pipeline, eval-wm, film
    "sweep_negative_lambda": Case("sweep world_model={run} sweep_dir={out} lambdas=[-1]", ("lambdas",)),
    "sweep_repeated_lambda": Case("sweep world_model={run} sweep_dir={out} lambdas=[1,1]", ("lambdas",)),
    "sweep_zero_seeds": Case("sweep world_model={run} sweep_dir={out} seeds=0", ("seeds",)),
    "compare_no_variants": Case("compare out={out} variants=[]", ("compare.variants",)),
    "compare_missing_variant": Case("compare out={out} variants=[{root}/gone.yaml]", ("gone.yaml",)),
    "pipeline_missing_collect": Case("pipeline out={out} collect={root}/gone.yaml", ("pipeline.collect", "gone")),
    "pipeline_zero_compare_seeds": Case("pipeline out={out} compare_seeds=0", ("compare_seeds",)),
    "eval_wm_missing_run": Case("eval-wm runs=[{root}/gone] out={out}", ("gone",)),
    "film_missing_world_model": Case("film world_model={root}/gone.pt out={out}/f.png", ("gone.pt",)),
    # command-line arguments
    "no_command": Case("", ("COMMAND",), None),
    "unknown_command": Case("train-world-model", ("train-world-model",), None),
    "unknown_flag": Case("train-wm --bogus", ("--bogus",), None),
    "config_without_file": Case("train-wm --config", ("--config",), None),
}


def argv(case: Case, files: Files, out: Path) -> list[str]:
    fill = {"data": files.data, "run": files.run, "root": files.root, "out": out}
    return [part.format(**fill) for part in case.argv.split()]


@pytest.mark.parametrize(("name", "case"), [pytest.param(name, case, id=name) for name, case in CASES.items()])
def test_bad_input_is_one_line_naming_it(name: str, case: Case, files: Files, tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    if case.error is None:  # argparse ends with SystemExit(2) after its one line
        with pytest.raises(SystemExit) as stopped:
            main(argv(case, files, out))
        code = stopped.value.code
    else:
        code = main(argv(case, files, out))
    lines = capsys.readouterr().err.splitlines()
    assert code not in (0, None), lines
    assert len(lines) == 1, lines
    assert lines[0].startswith("mopo") and "error: " in lines[0]
    for thing in case.names:
        assert thing in lines[0], (thing, lines[0])
    assert "(unexpected; rerun with --debug" not in lines[0]  # a known error, not the catch-all
    if case.error is not None:
        with pytest.raises(case.error):
            main(["--debug", *argv(case, files, out)])
