"""Every YAML in configs/ loads into its schema (unknown keys or wrong types would fail here)."""

from __future__ import annotations

from pathlib import Path

import pytest

from worldmodel.calibrate import CalibrateConfig
from worldmodel.config import load_config
from worldmodel.trainer import TrainConfig, resolve_schedule

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


def load_any(path: Path) -> object:
    """Loads a config file with the loader of its command (chosen by the file name)."""
    from envs.collect import CollectConfig
    from mopo.compare import CompareConfig
    from mopo.film import FilmConfig
    from mopo.pipeline import PipelineConfig
    from mopo.sweep import load_sweep_config
    from mopo.train import load_mopo_config

    loaders = {
        "collect": lambda p: load_config(CollectConfig, p),
        "wm_": lambda p: load_config(TrainConfig, p),
        "calibrate": lambda p: load_config(CalibrateConfig, p),
        "mopo": load_mopo_config,
        "sweep": load_sweep_config,
        "quick": lambda p: load_config(PipelineConfig, p),
        "film": lambda p: load_config(FilmConfig, p),
        "compare": lambda p: load_config(CompareConfig, p),
    }
    for prefix, loader in loaders.items():
        if path.name.startswith(prefix):
            return loader(path)
    raise AssertionError(f"no loader known for {path}; add it to load_any")


CONFIG_FILES = sorted(p for p in CONFIGS.rglob("*.yaml") if not p.name.startswith("thresholds"))
"""Every config file; frozen-thresholds files are data written by mopo calibrate (tests/worldmodel checks them)."""


@pytest.mark.parametrize("path", CONFIG_FILES, ids=lambda p: str(p.relative_to(CONFIGS)))
def test_config_loads(path: Path) -> None:
    config = load_any(path)
    if isinstance(config, TrainConfig) and config.schedule.mode != "adaptive" and config.schedule.mode != "scripted":
        resolve_schedule(config)


def test_quick_variants_differ_only_in_schedule_and_run_dir() -> None:
    fixed = load_config(TrainConfig, CONFIGS / "ant" / "wm_fixed32_quick.yaml")
    adaptive = load_config(TrainConfig, CONFIGS / "ant" / "wm_adaptive_quick.yaml")
    assert fixed.model == adaptive.model and fixed.data == adaptive.data and fixed.optim == adaptive.optim
    assert (fixed.schedule.mode, adaptive.schedule.mode) == ("fixed", "adaptive")
    assert fixed.run_dir != adaptive.run_dir
