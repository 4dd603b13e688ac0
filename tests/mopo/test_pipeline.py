"""The end-to-end job at tiny sizes: collect → world model → λ sweep → evaluation → report, then resume."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import pytest
import yaml

import mopo.experiments.pipeline
import mopo.experiments.sweep
from mopo.cli.main import main
from tests.mopo.test_train import TINY_WM, tiny_overrides
from worldmodel.base.config import load_config, parse_overrides


def _tiny_pipeline(tmp_path: Path) -> list[str]:
    """The ``mopo pipeline`` arguments of a tiny Ant job in ``tmp_path/out``."""
    collect = (
        "task: ant\nnum_envs: 4\niterations: 2\nnum_steps_per_env: 64\nmax_segment_length: 48\ntensorboard: false\n"
    )
    (tmp_path / "collect.yaml").write_text(collect)
    (tmp_path / "wm.yaml").write_text(yaml.safe_dump(parse_overrides(TINY_WM)))
    # The baseline: the same tiny model at the full 16-step horizon (the "fixed-32" of these 16-step windows).
    (tmp_path / "wm_fixed16.yaml").write_text(
        yaml.safe_dump(parse_overrides([*TINY_WM, "truncation.fixed_horizon=16"]))
    )
    cell = [
        o for o in tiny_overrides(Path("x"), Path("y")) if not o.startswith(("lambda=", "run_dir=", "world_model="))
    ]
    sweep = parse_overrides([*cell, "lambdas=[0.0, 1.0]", "seeds=1", "final_eval_starts=3"])
    (tmp_path / "sweep.yaml").write_text(yaml.safe_dump(sweep))
    out = tmp_path / "out"
    args = [
        "pipeline",
        f"out={out}",
        f"collect={tmp_path / 'collect.yaml'}",
        f"world_model={tmp_path / 'wm.yaml'}",
        f"baseline_world_model={tmp_path / 'wm_fixed16.yaml'}",
        f"sweep={tmp_path / 'sweep.yaml'}",
        "long_horizon=16",
    ]
    return args


@pytest.fixture(scope="module")
def local_job(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[str], Path]:
    """The tiny job run by ``mopo pipeline`` on the local backend: its arguments and its folder."""
    args = _tiny_pipeline(tmp_path_factory.mktemp("local_pipeline"))
    assert main(args) == 0
    return args, Path(args[1].removeprefix("out="))


@pytest.mark.slow
def test_pipeline_end_to_end_and_resume(local_job: tuple[list[str], Path], monkeypatch) -> None:
    args, out = local_job
    report = (out / "report" / "report.md").read_text()
    assert "## MOPO-PPO λ sweep" in report and "| 0 | 1 |" in report and "| 1 | 1 |" in report
    # The comparison comes first: its table (baseline first, the world model trained with fewer rollout steps),
    # the verdict and the figures.
    assert report.index("## World-model comparison") < report.index("## Dataset")
    assert "| wm_fixed16 | 1 |" in report and "| wm | 1 |" in report and "**Verdict.** wm (fixed):" in report
    assert (out / "world_model_baseline" / "cell.json").exists() and (out / "world_model" / "cell.json").exists()
    for name in ("compare_rmse_vs_compute.png", "compare_warmup_uncertainty.png"):
        assert f"]({name})" in report and (out / "report" / name).stat().st_size > 0
    for name in ("rmse_per_step.png", "returns_over_lambda.png", "curves_over_iterations.png"):
        assert (out / "report" / name).stat().st_size > 0
    for stage in ("collect", "world_model", "baseline_world_model", "sweep", "pipeline"):
        assert (out / "report" / "configs" / f"{stage}.yaml").exists()
    # The diagnostics: the behaviour policy evaluated as each cell's policy was (same starts, imagination, λ), by the
    # sweep for its yardstick and read from there, and the reward replay, between the sweep and the timings.
    sections = ("## MOPO-PPO λ sweep", "## Diagnostics: model or optimizer?", "### Reward replay", "## Time per stage")
    assert [report.index(section) for section in sections] == sorted(report.index(section) for section in sections)
    assert f"checkpoint `{out / 'collect' / 'ppo_final.pt'}`" in report and "sim − behaviour" in report
    assert "On the starts whose continuation is complete in the data" in report
    for name in ("lambda_0_seed_0", "lambda_1_seed_0"):
        behaviour = json.loads((out / "sweep" / "behaviour" / f"{name}.json").read_text())
        offline = json.loads((out / "sweep" / "cells" / name / "final_evaluation.json").read_text())
        assert behaviour["setup"]["policy_metadata"]["kind"] == "behaviour_policy"
        for key in ("start_rows", "eval", "penalty_lambda", "penalty", "world_model"):
            assert behaviour["setup"][key] == offline["setup"][key], key
    diagnostics = json.loads((out / "diagnostics" / "diagnostics.json").read_text())
    assert [pair["penalty_lambda"] for pair in diagnostics["pairs"]] == [0.0, 1.0]
    assert diagnostics["checkpoint"] == str(out / "collect" / "ppo_final.pt") and diagnostics["missing"] is None
    for pair, name in zip(diagnostics["pairs"], ("lambda_0_seed_0", "lambda_1_seed_0"), strict=True):  # one seed
        behaviour = json.loads((out / "sweep" / "behaviour" / f"{name}.json").read_text())
        assert pair["behaviour"]["simulated_return"] == pytest.approx(behaviour["simulated"]["return_mean"])
    assert diagnostics["reward_replay"]["data_agrees"] is True  # Ant: the total row by row

    # A rerun skips every finished stage: no collection, no world-model or policy training.
    def refuse(*args, **kwargs):
        raise AssertionError("a finished stage ran again")

    monkeypatch.setattr(mopo.experiments.pipeline, "collect", refuse)
    monkeypatch.setattr(mopo.experiments.sweep, "train_policy", refuse)
    # The pipeline's own world-model stage rewrites metrics.jsonl on resume; the baseline is not touched.
    trained = [out / "world_model" / "checkpoint.pt", *(out / "world_model_baseline").glob("*")]
    before = [path.stat().st_mtime_ns for path in trained]
    assert main(args) == 0
    assert [path.stat().st_mtime_ns for path in trained] == before


def _csv(path: Path, drop: tuple[str, ...]) -> list[dict[str, str]]:
    return [{k: v for k, v in row.items() if k not in drop} for row in csv.DictReader(path.open())]


def _numbers(data: Any) -> list[float]:
    """Every number in a JSON document, in key order (the paths, which name other folders, left out)."""
    if isinstance(data, dict):
        return [number for key in sorted(data) for number in _numbers(data[key])]
    if isinstance(data, list):
        return [number for item in data for number in _numbers(item)]
    return [data] if isinstance(data, int | float) else []


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["processes", "ray"])
def test_the_world_models_and_the_sweep_are_one_grid_with_the_local_numbers(
    backend: str, local_job: tuple[list[str], Path], tmp_path: Path
) -> None:
    ray = pytest.importorskip("ray") if backend == "ray" else None
    if ray is not None:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        updates: list[tuple[str, dict]] = []
        args = _tiny_pipeline(tmp_path)
        config = load_config(
            mopo.experiments.pipeline.PipelineConfig, None, [*args[1:], f"backend={backend}", "workers=2"]
        )
        mopo.experiments.pipeline.run_pipeline(config, progress=lambda stage, info: updates.append((stage, info)))
    finally:
        if ray is not None:
            ray.shutdown()
    # Both world models and the sweep's cells were cells of one grid; no stage trained anything on its own, and
    # each sweep cell started after the world model it trains in was done (beside the baseline, here). The sweep's
    # yardstick, the behaviour checkpoint evaluated by each cell's config, ran after the grid, in this process.
    grid = [info for stage, info in updates if stage == "world_models_and_sweep"]
    yardstick = [info for stage, info in updates if stage == "sweep" and info.get("phase") == "behaviour"]
    assert [(info["lambda"], info["cell"]) for info in yardstick] == [(0.0, 0), (1.0, 1)]
    assert [info for stage, info in updates if stage in ("world_model", "compare", "sweep")] == yardstick
    assert updates.index(("sweep", yardstick[0])) > updates.index(("world_models_and_sweep", grid[-1]))
    cells = [(info.get("variant", info.get("lambda")), info["status"]) for _, info in updates if "status" in info]
    assert sorted(str(name) for name, status in cells if status == "done") == ["0.0", "1.0", "wm", "wm_fixed16"]
    started = "queued" if backend == "ray" else "running"
    assert cells.index(("wm", "done")) < min(cells.index((0.0, started)), cells.index((1.0, started)))
    # The numbers are the local job's: comparison, sweep, world-model evaluation and diagnostics.
    out, local = tmp_path / "out", local_job[1]
    walls = ("run_dir", "wall_s", "reach_wall_s")
    assert _csv(out / "compare" / "compare.csv", walls) == _csv(local / "compare" / "compare.csv", walls)
    assert _csv(out / "sweep" / "sweep.csv", ("run_dir",)) == _csv(local / "sweep" / "sweep.csv", ("run_dir",))
    for name in ("world_model_eval/eval.json", "diagnostics/diagnostics.json", "sweep/cells/lambda_1_seed_0/cell.json"):
        assert _numbers(json.loads((out / name).read_text())) == _numbers(json.loads((local / name).read_text()))
    for name in ("lambda_0_seed_0", "lambda_1_seed_0"):
        theirs, ours = (json.loads((run / "sweep" / "behaviour" / f"{name}.json").read_text()) for run in (out, local))
        assert _numbers({**theirs, "provenance": None}) == _numbers({**ours, "provenance": None})
    assert "sim − behaviour" in (out / "report" / "report.md").read_text()
    timings = json.loads((out / "timings.json").read_text())
    assert set(timings) == {"collect_s", "world_models_and_sweep_s", "world_model_eval_s", "diagnostics_s"}
