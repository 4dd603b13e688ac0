"""The cell engine on a real local Ray instance (2 CPUs): sweeps and comparisons equal the local backend's, a
failing cell is retried once and named while the others finish, and folders finished by one backend are read back
by the other without rerunning."""

from __future__ import annotations

import csv
import json
from collections.abc import Iterator
from pathlib import Path

import pytest
import torch

from mopo.experiments.cells import CellJob, CellsConfig, CellsFailedError, run_cells
from mopo.experiments.compare import CompareConfig, run_compare
from mopo.experiments.sweep import load_sweep_config, run_sweep
from tests.mopo import test_compare, test_sweep
from worldmodel.base.config import load_config
from worldmodel.base.errors import ConfigError

ray = pytest.importorskip("ray")
sweep_overrides = test_sweep.sweep_overrides
wm_run = test_sweep.wm_run  # module fixtures: a tiny world model, and the tiny comparison configs
variants = test_compare.variants


@pytest.fixture(scope="module")
def ray_instance() -> Iterator[None]:
    """One real Ray instance for the module; the engine uses it and leaves it running."""
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


@pytest.fixture
def one_thread() -> Iterator[None]:
    """Local cells with the 1 torch thread of a ray cell (cell_cpus=1): CPU kernels may sum in another order
    with more threads, and the comparison below is exact."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


CELL_NAMES = ("lambda_0_seed_0", "lambda_2_seed_0")


def _rows(path: Path, drop: tuple[str, ...]) -> list[dict[str, str]]:
    return [{k: v for k, v in row.items() if k not in drop} for row in csv.DictReader(path.open())]


def _mtimes(folder: Path) -> dict[str, int]:
    return {str(path): path.stat().st_mtime_ns for path in folder.rglob("*") if path.is_file()}


def test_sweep_on_ray_equals_local_and_each_reads_back_the_other(
    ray_instance, one_thread, wm_run: Path, tmp_path: Path
) -> None:
    updates: list[dict] = []
    on_ray, local = tmp_path / "ray", tmp_path / "local"
    run_sweep(*load_sweep_config(None, [*sweep_overrides(wm_run, on_ray, "[0.0, 2.0]"), "backend=ray"]), updates.append)
    run_sweep(*load_sweep_config(None, sweep_overrides(wm_run, local, "[0.0, 2.0]")))
    rows = _rows(on_ray / "sweep.csv", ("run_dir",))
    assert [row["penalty_lambda"] for row in rows] == ["0.0", "2.0"]
    assert rows == _rows(local / "sweep.csv", ("run_dir",))  # every number to the last digit written
    statuses = {(u["cell"], u["lambda"], u["status"]) for u in updates if "status" in u}
    assert statuses == {(0, 0.0, "queued"), (1, 2.0, "queued"), (0, 0.0, "done"), (1, 2.0, "done")}

    # A sweep finished on Ray is read back by the local backend and vice versa: no cell file is rewritten.
    for folder, backend in ((on_ray, "local"), (local, "ray")):
        before = _mtimes(folder / "cells")
        again = run_sweep(
            *load_sweep_config(None, [*sweep_overrides(wm_run, folder, "[0.0, 2.0]"), f"backend={backend}"])
        )
        assert _mtimes(folder / "cells") == before
        assert [cell["run_dir"] for cell in again["cells"]] == [str(folder / "cells" / n) for n in CELL_NAMES]


def test_compare_on_ray_equals_local(ray_instance, one_thread, variants, tmp_path: Path) -> None:
    results = {}
    for backend in ("ray", "local"):
        overrides = [f"variants=[{variants[0]}]", "seeds=2", f"out={tmp_path / backend}", f"backend={backend}"]
        results[backend] = run_compare(load_config(CompareConfig, None, [*overrides, "long_horizon=32"]))
    assert [c["status"] for c in results["ray"]["cells"]] == ["trained", "trained"]
    # Everything but the wall times (and the folders) is a function of the seed.
    drop = ("run_dir", "wall_s", "reach_wall_s")
    assert _rows(tmp_path / "ray" / "compare.csv", drop) == _rows(tmp_path / "local" / "compare.csv", drop)


def marker_cell(folder: str, mode: str, progress=None) -> dict:
    """A cell that writes ``<folder>/cell.json``; ``flaky`` fails on its first run (a marker file remembers the
    run across processes), ``broken`` on every run."""
    path = Path(folder)
    path.mkdir(parents=True, exist_ok=True)
    if mode == "broken":
        raise ValueError(f"{path.name} always fails")
    if mode == "flaky" and not (path / "tried").exists():
        (path / "tried").write_text("")
        raise RuntimeError(f"{path.name} fails on its first run")
    (path / "cell.json").write_text(json.dumps({"mode": mode}))
    return {"mode": mode}


@pytest.mark.parametrize("backend", ["local", "ray"])
def test_a_failing_cell_is_retried_once_then_named_while_the_others_finish(
    ray_instance, backend: str, tmp_path: Path
) -> None:
    modes = ("ok", "flaky", "broken", "ok2")
    jobs = [CellJob(mode, {"variant": mode}, (str(tmp_path / mode), mode)) for mode in modes]
    updates: list[dict] = []
    with pytest.raises(CellsFailedError, match=r"1 cell\(s\) failed twice .*: broken \(broken: ValueError") as error:
        run_cells(jobs, marker_cell, CellsConfig(backend=backend), updates.append)
    assert set(error.value.failures) == {"broken"}
    assert [(tmp_path / mode / "cell.json").is_file() for mode in modes] == [True, True, False, True]
    retries = {u["variant"]: u["status"] for u in updates if u["status"].startswith("retrying after")}
    assert retries == {
        "flaky": "retrying after RuntimeError: flaky fails on its first run",
        "broken": "retrying after ValueError: broken always fails",
    }
    last = {u["variant"]: u["status"] for u in updates}
    assert last == {"ok": "done", "flaky": "done", "broken": "failed: ValueError: broken always fails", "ok2": "done"}

    records = run_cells(jobs[:2], marker_cell, CellsConfig(backend=backend))  # the others in order, no error
    assert records == [{"mode": "ok"}, {"mode": "flaky"}]


def test_bad_engine_config_is_named() -> None:
    with pytest.raises(ConfigError, match="expected one of"):
        load_config(CellsConfig, None, ["backend=dask"])
    with pytest.raises(ConfigError, match="cell_cpus"):
        CellsConfig(cell_cpus=0)
    with pytest.raises(ConfigError, match="cell_gpus"):
        CellsConfig(cell_gpus=-1)
