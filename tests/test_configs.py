"""Every YAML in configs/ loads into its schema, and the stacked world-model configs give the runs the old per-run
files gave (the same data, run folder, truncation, model size, optimizer and loss)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from mopo.cli.main import build_parser
from mopo.experiments.compare import CompareConfig
from mopo.experiments.pipeline import PipelineConfig
from mopo.experiments.variants import as_variant
from worldmodel.base.config import load_config, to_dict, upgrade
from worldmodel.base.errors import ConfigError
from worldmodel.run.train_config import TrainConfig, resolve_schedule
from worldmodel.training.calibrate import CalibrateConfig

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "configs"


def load_any(path: Path) -> object:
    """Loads a config file with the loader of its command (chosen by the file name)."""
    from envs.collection.collect import CollectConfig
    from mopo.experiments.sweep import load_sweep_config
    from mopo.policy.mopo_config import MopoConfig
    from mopo.reports.film import FilmConfig

    loaders = {
        "collect": lambda p: load_config(CollectConfig, p),
        "wm": lambda p: load_config(TrainConfig, p),
        "calibrate": lambda p: load_config(CalibrateConfig, p),
        "mopo": lambda p: load_config(MopoConfig, p),
        "sweep": load_sweep_config,
        "quick": lambda p: load_config(PipelineConfig, p),
        "medium": lambda p: load_config(PipelineConfig, p),
        "film": lambda p: load_config(FilmConfig, p),
        "compare": lambda p: load_config(CompareConfig, p),
    }
    name = "wm" if path.parent.name == "wm" else path.name
    for prefix, loader in loaders.items():
        if name.startswith(prefix):
            return loader(path)
    raise AssertionError(f"no loader known for {path}; add it to load_any")


CONFIG_FILES = sorted(p for p in CONFIGS.rglob("*.yaml") if not p.name.startswith("thresholds"))
"""Every config file; frozen-thresholds files are data written by mopo calibrate (tests/worldmodel checks them)."""


@pytest.fixture(autouse=True)
def _in_repository_root(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(ROOT)  # config files name each other relative to the repository root


@pytest.mark.parametrize("path", CONFIG_FILES, ids=lambda p: str(p.relative_to(CONFIGS)))
def test_config_loads(path: Path) -> None:
    config = load_any(path)
    if isinstance(config, TrainConfig) and config.truncation.mode in ("fixed", "rwmu"):
        resolve_schedule(config)


def _old_wm_configs() -> dict[str, tuple[list[str], list[str]]]:
    """The world-model files configs/ had before the variants were shared: old path -> (new files, overrides).

    An old ``configs/<robot>/wm_<variant>[_quick].yaml`` is now the robot's ``wm.yaml``, the shared variant
    ``configs/wm/<file>.yaml`` and, for the quick tier, the robot's ``wm_quick.yaml``; its run folder is
    ``run_dir=runs/wm/<robot>_<variant>[_quick]`` on the command line.
    """
    variants = {  # old variant name -> (shared file, overrides)
        "adaptive": ("adaptive", []),
        "fixed32": ("fixed32", []),
        "fixed8": ("fixed8", []),
        "rwmu": ("rwmu", []),
        "mc_dropout_p01": ("mc_dropout", []),
        "mc_dropout_p04": ("mc_dropout", ["model.dropout=0.4"]),
        "mc_dropout_p08": ("mc_dropout", ["model.dropout=0.8"]),
    }
    ant_only = {
        "adaptive_anchor4": ("adaptive", ["truncation.anchor=4"]),
        "adaptive_anchor6": ("adaptive", ["truncation.anchor=6"]),
        "adaptive_anchor8": ("adaptive", ["truncation.anchor=8"]),
        "scripted": ("scripted", ["truncation.scripted_from=runs/wm/ant_adaptive"]),
    }
    table = {}
    for robot, robot_variants in (("ant", {**variants, **ant_only}), ("anymal", variants)):
        for variant, (file, overrides) in robot_variants.items():
            files = [f"configs/{robot}/wm.yaml", f"configs/wm/{file}.yaml"]
            table[f"configs/{robot}/wm_{variant}.yaml"] = (files, [*overrides, f"run_dir=runs/wm/{robot}_{variant}"])
            quick = [o.replace("ant_adaptive", "ant_adaptive_quick") for o in overrides]
            table[f"configs/{robot}/wm_{variant}_quick.yaml"] = (
                [*files, f"configs/{robot}/wm_quick.yaml"],
                [*quick, f"run_dir=runs/wm/{robot}_{variant}_quick"],
            )
    for variant in ("adaptive", "fixed32"):
        files = ["configs/ant/wm.yaml", f"configs/wm/{variant}.yaml", "configs/ant27/wm_quick.yaml"]
        table[f"configs/ant27/wm_{variant}_quick.yaml"] = (files, [f"run_dir=runs/wm/ant27_{variant}_quick"])
    return table


OLD_WM_CONFIGS = _old_wm_configs()
"""Old world-model config path -> (config files to stack, overrides); README.md's commands follow it."""

TRUNCATION = {  # variant -> (mode, anchor, fixed_horizon, model kind, dropout), as the old files set them
    "adaptive": ("adaptive", 2, 32, "ensemble", None),
    "adaptive_anchor4": ("adaptive", 4, 32, "ensemble", None),
    "adaptive_anchor6": ("adaptive", 6, 32, "ensemble", None),
    "adaptive_anchor8": ("adaptive", 8, 32, "ensemble", None),
    "fixed32": ("fixed", 2, 32, "ensemble", None),
    "fixed8": ("fixed", 2, 8, "ensemble", None),
    "rwmu": ("rwmu", 2, 32, "ensemble", None),
    "scripted": ("scripted", 2, 32, "ensemble", None),
    "mc_dropout_p01": ("adaptive", 2, 32, "mc_dropout", 0.1),
    "mc_dropout_p04": ("adaptive", 2, 32, "mc_dropout", 0.4),
    "mc_dropout_p08": ("adaptive", 2, 32, "mc_dropout", 0.8),
}


@pytest.mark.parametrize("old", sorted(OLD_WM_CONFIGS), ids=lambda p: p.removeprefix("configs/"))
def test_stacked_world_model_configs_match_the_old_runs(old: str) -> None:
    files, overrides = OLD_WM_CONFIGS[old]
    config = load_config(TrainConfig, files, overrides)
    robot, name = Path(old).parent.name, Path(old).stem.removeprefix("wm_")
    quick = name.endswith("_quick")
    variant = name.removesuffix("_quick")
    mode, anchor, fixed_horizon, kind, dropout = TRUNCATION[variant]
    tier = "quick" if quick else "paper"
    assert config.run_dir == f"runs/wm/{robot}_{name}"
    assert config.data.path == f"runs/collect/{robot}_{tier}/dataset"
    thresholds = f"configs/{robot}/thresholds{'_quick' if quick else ''}.yaml"
    truncation = config.truncation
    assert (truncation.mode, truncation.anchor, truncation.fixed_horizon, truncation.threshold_file) == (
        mode,
        anchor,
        fixed_horizon,
        thresholds,
    )
    assert (truncation.iterations, truncation.warmup_single_iterations, truncation.warmup_full_iterations) == (
        (75, 25, 5) if quick else (150, 50, 10)
    )
    assert (config.model.kind, config.model.hidden_size, config.model.feedback) == (
        kind,
        128 if quick else 256,
        "mean" if kind == "mc_dropout" else "per_head",
    )
    if dropout is not None:
        assert config.model.dropout == dropout
    assert (config.optim.lr, config.optim.batch_size, config.optim.minibatches_per_iteration) == (
        (1e-3, 64, 16) if quick else (1e-3, 1024, 20)
    )
    assert config.loss.state == ("mse" if quick else TrainConfig().loss.state)
    assert (config.device, config.torch_threads) == (("cpu", 1) if quick else ("auto", 0))
    if variant == "scripted":
        assert truncation.scripted_from == f"runs/wm/ant_adaptive{'_quick' if quick else ''}"
    assert not (ROOT / old).exists(), "the old per-run file is back; keep one file per robot, variant and tier"


def test_comparison_cells_keep_their_names_and_configs() -> None:
    for robot in ("ant", "anymal"):
        compare = load_config(CompareConfig, f"configs/{robot}/compare_quick.yaml")
        variants = [as_variant(spec) for spec in compare.variants]
        names = ["wm_fixed32_quick", "wm_adaptive_quick", "wm_fixed8_quick", "wm_rwmu_quick"]
        anchors = [f"wm_adaptive_a{k}_quick" for k in (4, 6, 8)] if robot == "anymal" else []
        assert [v.name for v in variants] == names + anchors  # the cell folders of runs/compare/<robot>_quick
        for variant, k in zip(variants[len(names) :], (4, 6, 8), strict=False):  # the anchor ablation
            assert load_config(TrainConfig, variant.files, variant.overrides).truncation.anchor == k
        for variant in variants[: len(names)]:
            old_files, old_overrides = OLD_WM_CONFIGS[f"configs/{robot}/{variant.name}.yaml"]
            assert load_config(TrainConfig, variant.files, variant.overrides).truncation == (
                load_config(TrainConfig, old_files, old_overrides).truncation
            )
        pipeline = load_config(PipelineConfig, f"configs/{robot}/quick.yaml")
        assert (as_variant(pipeline.world_model).name, as_variant(pipeline.baseline_world_model).name) == (
            "wm_adaptive_quick",
            "wm_fixed32_quick",
        )


def test_calibration_trains_the_quick_fixed32_world_model() -> None:
    calibrate = load_config(CalibrateConfig, "configs/ant/calibrate_quick.yaml")
    config = load_config(TrainConfig, calibrate.train_config)
    files, overrides = OLD_WM_CONFIGS["configs/ant/wm_fixed32_quick.yaml"]
    assert config.truncation == load_config(TrainConfig, files, overrides).truncation
    assert config.data == load_config(TrainConfig, files).data


def test_later_config_files_override_earlier_ones_on_the_command_line() -> None:
    args = build_parser().parse_args(
        ["train-wm", "--config", "configs/ant/wm.yaml", "--config", "configs/wm/fixed8.yaml", "seed=3"]
    )
    config = load_config(TrainConfig, args.config, args.overrides)
    assert (config.truncation.mode, config.truncation.fixed_horizon, config.seed) == ("fixed", 8, 3)
    later = load_config(TrainConfig, [*args.config, "configs/wm/adaptive.yaml"])
    assert later.truncation.mode == "adaptive"


def test_old_config_keys_are_refused_with_the_new_name() -> None:
    with pytest.raises(ConfigError, match="'schedule' is now 'truncation'"):
        load_config(TrainConfig, None, ["schedule.mode=fixed"])
    from mopo.policy.mopo_config import MopoConfig

    with pytest.raises(ConfigError, match="'schedule' is now 'learning_rate_schedule'"):
        load_config(MopoConfig, None, ["ppo.schedule=fixed"])


def test_a_removed_config_file_is_named() -> None:
    with pytest.raises(ConfigError, match=r"wm_adaptive_quick\.yaml does not exist"):
        load_config(TrainConfig, "configs/ant/wm_adaptive_quick.yaml")
    assert os.path.isfile(CONFIGS / "README.md")


def test_configs_saved_before_the_renames_upgrade_to_the_same_config() -> None:
    from mopo.policy.mopo_config import MopoConfig

    trained = to_dict(load_config(TrainConfig, ["configs/ant/wm.yaml", "configs/wm/fixed8.yaml"]))
    saved = {("schedule" if key == "truncation" else key): value for key, value in trained.items()}
    assert upgrade(TrainConfig, saved) == trained
    policy = to_dict(load_config(MopoConfig, "configs/ant/mopo_quick.yaml", ["ppo.learning_rate_schedule=fixed"]))
    ppo = {("schedule" if key == "learning_rate_schedule" else key): value for key, value in policy["ppo"].items()}
    assert upgrade(MopoConfig, {**policy, "ppo": ppo}) == policy


def test_rsl_rl_gets_its_own_name_for_the_learning_rate_schedule() -> None:
    from envs.collection.ppo import runner_config
    from mopo.policy.mopo_config import MopoConfig

    algorithm = runner_config(load_config(MopoConfig, None, ["ppo.learning_rate_schedule=fixed"]))["algorithm"]
    assert algorithm["schedule"] == "fixed" and "learning_rate_schedule" not in algorithm
