"""Every YAML in configs/ loads into its schema (unknown keys or wrong types would fail here)."""

from __future__ import annotations

from pathlib import Path

import pytest

from worldmodel.calibrate import CalibrateConfig
from worldmodel.config import load_config
from worldmodel.trainer import TrainConfig, resolve_schedule

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


def schema_for(path: Path) -> type | None:
    from envs.collect import CollectConfig

    prefixes = {"collect": CollectConfig, "wm_": TrainConfig, "calibrate": CalibrateConfig}
    for prefix, schema in prefixes.items():
        if path.name.startswith(prefix):
            return schema
    try:
        from mopo.train import MopoConfig
        from mopo.pipeline import PipelineConfig
        from mopo.sweep import SweepConfig
    except ImportError:
        return None
    return {"mopo": MopoConfig, "sweep": SweepConfig, "pipeline": PipelineConfig}.get(path.stem.split("_")[0])


@pytest.mark.parametrize("path", sorted(CONFIGS.rglob("*.yaml")), ids=lambda p: str(p.relative_to(CONFIGS)))
def test_config_loads(path: Path) -> None:
    if path.name.startswith("thresholds"):
        pytest.skip("thresholds files are data written by mopo calibrate, not configs")
    schema = schema_for(path)
    assert schema is not None, f"no schema known for {path}; add it to schema_for"
    config = load_config(schema, path)
    if isinstance(config, TrainConfig) and config.schedule.mode != "adaptive" and config.schedule.mode != "scripted":
        resolve_schedule(config)


def test_quick_variants_differ_only_in_schedule_and_run_dir() -> None:
    fixed = load_config(TrainConfig, CONFIGS / "ant" / "wm_fixed32_quick.yaml")
    adaptive = load_config(TrainConfig, CONFIGS / "ant" / "wm_adaptive_quick.yaml")
    assert fixed.model == adaptive.model and fixed.data == adaptive.data and fixed.optim == adaptive.optim
    assert (fixed.schedule.mode, adaptive.schedule.mode) == ("fixed", "adaptive")
    assert fixed.run_dir != adaptive.run_dir
