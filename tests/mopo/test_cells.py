"""The cell engine on every backend (local; processes; a real local Ray instance with 2 CPUs): sweeps and comparisons
equal the local backend's to the last digit written, a failing cell is retried once and named while the others
finish, a cell waits for the cells it needs and is not run when one of them fails, and folders finished by one
backend are read back by another without rerunning."""

from __future__ import annotations

import contextlib
import csv
import json
from collections.abc import Iterator
from pathlib import Path

import pytest
import torch

from mopo.experiments.cells import CellJob, CellsConfig, CellsFailedError, PrerequisiteFailedError, run_cells
from mopo.experiments.compare import CompareConfig, run_compare
from mopo.experiments.sweep import load_sweep_config, run_sweep
from tests.mopo import test_compare, test_sweep
from tests.mopo.cell_functions import marker_cell
from worldmodel.base.config import load_config
from worldmodel.base.errors import ConfigError

sweep_overrides = test_sweep.sweep_overrides
wm_run = test_sweep.wm_run  # module fixtures: a tiny world model, and the tiny comparison configs
variants = test_compare.variants

PARALLEL = ("processes", "ray")
"""The backends that run cells away from this process, each compared with the local one."""


@pytest.fixture(scope="module")
def ray_instance() -> Iterator[None]:
    """One real Ray instance for the module (skipped without Ray); the engine uses it and leaves it running."""
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def _engine(request: pytest.FixtureRequest, backend: str) -> list[str]:
    """The engine overrides of ``backend`` (two cells at a time), with the module's Ray instance for ray."""
    if backend == "ray":
        request.getfixturevalue("ray_instance")
    return [f"backend={backend}", "workers=2"]


@contextlib.contextmanager
def _one_thread() -> Iterator[None]:
    """Local cells with the 1 torch thread of a cell away from this process (cell_cpus=1): CPU kernels may sum in
    another order with more threads, and the comparisons below are exact."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


CELL_NAMES = ("lambda_0_seed_0", "lambda_2_seed_0")


def _rows(path: Path, drop: tuple[str, ...]) -> list[dict[str, str]]:
    return [{k: v for k, v in row.items() if k not in drop} for row in csv.DictReader(path.open())]


def _mtimes(folder: Path) -> dict[str, int]:
    return {str(path): path.stat().st_mtime_ns for path in folder.rglob("*") if path.is_file()}


def _iterations(updates: list[dict]) -> list[tuple[int, int]]:
    """(cell, iteration) of the cells' own progress updates."""
    return sorted((update["cell"], update["iteration"]) for update in updates if "iteration" in update)


@pytest.fixture(scope="module")
def local_sweep(wm_run: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[dict]]:
    """The tiny λ ∈ {0, 2} sweep on the local backend, and its progress updates."""
    folder, updates = tmp_path_factory.mktemp("local_sweep"), []
    with _one_thread():
        run_sweep(*load_sweep_config(None, sweep_overrides(wm_run, folder, "[0.0, 2.0]")), updates.append)
    return folder, updates


@pytest.mark.parametrize("backend", PARALLEL)
def test_a_sweep_equals_the_local_one_and_each_reads_back_the_other(
    request: pytest.FixtureRequest, backend: str, local_sweep: tuple[Path, list[dict]], wm_run: Path, tmp_path: Path
) -> None:
    local, local_updates = local_sweep
    updates: list[dict] = []
    engine = _engine(request, backend)
    run_sweep(*load_sweep_config(None, [*sweep_overrides(wm_run, tmp_path, "[0.0, 2.0]"), *engine]), updates.append)
    rows = _rows(tmp_path / "sweep.csv", ("run_dir",))
    assert [row["penalty_lambda"] for row in rows] == ["0.0", "2.0"]
    assert rows == _rows(local / "sweep.csv", ("run_dir",))  # every number to the last digit written
    for name in CELL_NAMES:
        records = [json.loads((folder / "cells" / name / "cell.json").read_text()) for folder in (tmp_path, local)]
        theirs, ours = ({k: v for k, v in record.items() if k != "run_dir"} for record in records)
        assert theirs == ours
    # The yardstick: the behaviour checkpoint evaluated by each cell's own config, in this process after the cells,
    # into behaviour/, with the local sweep's numbers.
    for name in CELL_NAMES:
        theirs, ours = (json.loads((folder / "behaviour" / f"{name}.json").read_text()) for folder in (tmp_path, local))
        for key in ("simulated", "imagined", "per_start"):
            assert theirs[key] == ours[key], key
    assert [u["cell"] for u in updates if u.get("phase") == "behaviour"] == [0, 1]
    first = "queued" if backend == "ray" else "running"
    statuses = {(u["cell"], u["lambda"], u["status"]) for u in updates if "status" in u}
    assert statuses == {(0, 0.0, first), (1, 2.0, first), (0, 0.0, "done"), (1, 2.0, "done")}
    if backend == "processes":  # the cells' own updates come back, tagged with their cell, as locally
        assert _iterations(updates) == _iterations(local_updates) != []

    # A sweep finished on one backend is read back by the other and vice versa: no cell file is rewritten.
    for folder, other in ((tmp_path, "local"), (local, backend)):
        before = _mtimes(folder / "cells") | _mtimes(folder / "behaviour")
        again = run_sweep(
            *load_sweep_config(None, [*sweep_overrides(wm_run, folder, "[0.0, 2.0]"), f"backend={other}"])
        )
        assert _mtimes(folder / "cells") | _mtimes(folder / "behaviour") == before  # the yardsticks read back too
        assert [cell["run_dir"] for cell in again["cells"]] == [str(folder / "cells" / n) for n in CELL_NAMES]
        assert all(cell["yardstick"]["missing"] is None for cell in again["cells"])


@pytest.fixture(scope="module")
def local_comparison(variants, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The tiny comparison (fixed-32, 2 seeds) on the local backend."""
    out = tmp_path_factory.mktemp("local_comparison")
    with _one_thread():
        run_compare(load_config(CompareConfig, None, [f"variants=[{variants[0]}]", "seeds=2", f"out={out}"]))
    return out


@pytest.mark.parametrize("backend", PARALLEL)
def test_a_comparison_equals_the_local_one(
    request: pytest.FixtureRequest, backend: str, local_comparison: Path, variants, tmp_path: Path
) -> None:
    overrides = [f"variants=[{variants[0]}]", "seeds=2", f"out={tmp_path}", *_engine(request, backend)]
    result = run_compare(load_config(CompareConfig, None, overrides))
    assert [c["status"] for c in result["cells"]] == ["trained", "trained"]
    # Everything but the wall times (and the folders) is a function of the seed.
    drop = ("run_dir", "wall_s", "reach_wall_s")
    assert _rows(tmp_path / "compare.csv", drop) == _rows(local_comparison / "compare.csv", drop)


def _marker_jobs(folder: Path, modes: dict[str, str], after: dict[str, tuple[str, ...]] | None = None) -> list:
    after = after or {}
    return [
        CellJob(n, {"variant": n}, marker_cell, (str(folder / n), mode), after.get(n, ())) for n, mode in modes.items()
    ]


@pytest.mark.parametrize("backend", ["local", *PARALLEL])
def test_a_failing_cell_is_retried_once_then_named_while_the_others_finish(
    request: pytest.FixtureRequest, backend: str, tmp_path: Path
) -> None:
    engine = load_config(CellsConfig, None, _engine(request, backend))
    modes = ("ok", "flaky", "broken", "ok2")
    jobs = _marker_jobs(tmp_path, {mode: mode for mode in modes})
    updates: list[dict] = []
    with pytest.raises(CellsFailedError, match=r"1 cell\(s\) failed twice .*: broken \(broken: ValueError") as error:
        run_cells(jobs, engine, updates.append)
    assert set(error.value.failures) == {"broken"}
    assert [(tmp_path / mode / "cell.json").is_file() for mode in modes] == [True, True, False, True]
    retries = {u["variant"]: u["status"] for u in updates if u["status"].startswith("retrying after")}
    assert retries == {
        "flaky": "retrying after RuntimeError: flaky fails on its first run",
        "broken": "retrying after ValueError: broken always fails",
    }
    last = {u["variant"]: u["status"] for u in updates}
    assert last == {"ok": "done", "flaky": "done", "broken": "failed: ValueError: broken always fails", "ok2": "done"}

    records = run_cells(jobs[:2], engine)  # the others in order, no error
    assert records == [{"mode": "ok"}, {"mode": "flaky"}]


@pytest.mark.parametrize("backend", ["local", *PARALLEL])
def test_a_cell_starts_after_the_cells_it_needs_and_is_not_run_when_one_fails(
    request: pytest.FixtureRequest, backend: str, tmp_path: Path
) -> None:
    modes = {"a": "ok", "b": "broken", "c": "needs:a", "d": "ok", "e": "ok", "f": "ok"}
    jobs = _marker_jobs(tmp_path, modes, {"c": ("a",), "d": ("b",), "e": ("c", "d")})
    updates: list[dict] = []
    message = r"1 cell\(s\) failed twice \(run and retry\) and 2 were not run, needing a failed one: b, d, e \(b: "
    with pytest.raises(CellsFailedError, match=message) as error:
        run_cells(jobs, load_config(CellsConfig, None, _engine(request, backend)), updates.append)
    failures = error.value.failures
    assert (
        isinstance(failures["d"], PrerequisiteFailedError)
        and str(failures["d"]) == "not run: it needs cell b, which failed"
    )
    assert str(failures["e"]) == "not run: it needs cell d, which failed"
    assert [(tmp_path / name).exists() for name in modes] == [True, True, True, False, False, True]
    last = {u["variant"]: u["status"] for u in updates}
    assert (
        last["c"] == "done" and last["d"] == "failed: PrerequisiteFailedError: not run: it needs cell b, which failed"
    )
    assert not [u for u in updates if u["variant"] == "c" and u["status"].startswith("retrying")]  # c waited for a


def test_bad_engine_config_is_named() -> None:
    with pytest.raises(ConfigError, match="expected one of"):
        load_config(CellsConfig, None, ["backend=dask"])
    with pytest.raises(ConfigError, match="cell_cpus"):
        CellsConfig(cell_cpus=0)
    with pytest.raises(ConfigError, match="cell_gpus"):
        CellsConfig(cell_gpus=-1)
    with pytest.raises(ConfigError, match="workers"):
        load_config(CellsConfig, None, ["workers=-1"])
