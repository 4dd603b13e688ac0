"""Kills anywhere (issue 21, item 2): real ``train-wm``, ``train-policy``, ``sweep`` and ``pipeline`` runs SIGKILLed at
seeded random moments of every phase (set-up, training, checkpoints, final evaluations, exports, the sweep's
yardsticks, reports), rerun until they finish, end with the artifacts of an uninterrupted run
(tests/reliability/kill_harness.py, tests/reliability/run_comparison.py): the same tensors bit for bit, the same
metric rows, reports, tables and exports, wall-clock readings aside. A Ray worker killed mid-cell is retried and the
sweep gives the same CSV; a second ``train-policy`` on a folder in use is refused.

Kill points per command: ``MOPO_KILLS`` (default :data:`DEFAULT_KILLS`, what CI runs), drawn from ``MOPO_KILL_SEED``
(default 0). With ``MOPO_KILL_REPORT=<file>`` each test appends its tally as a JSON line (RELIABILITY.md's table).
"""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import torch
import yaml

from mopo.experiments.sweep import load_sweep_config, run_sweep
from tests.mopo.test_pipeline import _tiny_pipeline
from tests.reliability.kill_harness import (
    Command,
    Phase,
    fresh,
    innermost,
    kill_anywhere,
    report,
    uninterrupted,
)
from tests.reliability.launcher import ROOT, Launcher
from tests.reliability.run_comparison import Rules, differences
from tests.reliability.test_interrupted_policy import (
    iteration_steps,
    policy_overrides,
    sweep_overrides,
    sweep_rows,
    wm_run,
)
from tests.worldmodel.test_trainer import TINY

__all__ = ["wm_run"]  # the module fixture: a tiny world model on a tiny real Ant collection

DEFAULT_KILLS = {"train-wm": 4, "train-policy": 5, "sweep": 3, "pipeline": 3}
"""Kill points per command in the default run (CI): one per phase of ``train-wm`` and ``train-policy`` (the export
included), a few spread over the sweep's and the pipeline's phases. ``MOPO_KILLS=20`` gives every command 20
(RELIABILITY.md has the tally), ``MOPO_KILLS=0`` skips the kill tests."""
SEED = int(os.environ.get("MOPO_KILL_SEED", "0"))


def kills_for(command: str) -> int:
    """The kill points of ``command``'s test (skipped at 0)."""
    kills = int(os.environ.get("MOPO_KILLS", DEFAULT_KILLS[command]))
    if kills == 0:
        pytest.skip(f"{command}: MOPO_KILLS=0, no kill points")
    return kills


@pytest.fixture(scope="module")
def launcher(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Launcher]:
    server = Launcher(tmp_path_factory.mktemp("launcher") / "server.log")
    yield server
    server.close()


def has_rows(path: Path, rows: int = 1, marker: str = "") -> bool:
    """``path`` holds at least ``rows`` complete JSONL rows (containing ``marker``)."""
    try:
        lines = path.read_text().split("\n")[:-1]  # a row being written has no newline yet
    except FileNotFoundError:
        return False
    return sum(marker in line for line in lines) >= rows


def outside_the_command(frames: list[str]) -> str:
    """Where a kill landed that is in none of the command's own stages: in ``mopo.cli.main.main`` around them
    (arguments, configs, the summary it prints), or in no frame of it (after it returned: the interpreter's exit; the
    fork server's child calls it at once, so there is no start-up before it)."""
    return "command line (arguments, configs, summary)" if frames else "exit (after the command returned)"


# ----------------------------------------------------------------------------------------------------------------
# train-wm
# ----------------------------------------------------------------------------------------------------------------

WM_ITERATIONS = 8
WM_ARGS = [*TINY, f"truncation.iterations={WM_ITERATIONS}", "log.checkpoint_interval=3", "torch_threads=1"]
WM_PHASES = (
    Phase("set-up", lambda run, since: True),
    Phase("training", lambda run, since: fresh(run / "metrics.jsonl", since)),  # opened as training starts
    Phase("after a checkpoint", lambda run, since: fresh(run / "checkpoint.pt", since)),
    Phase(
        "final checkpoint and calibration",
        lambda run, since: fresh(run / "metrics.jsonl", since) and has_rows(run / "metrics.jsonl", WM_ITERATIONS),
    ),
)


def classify_train_wm(frames: list[str], run: Path) -> str:
    """Where in ``_run_train_wm`` (mopo/cli/main.py) and the trainer (worldmodel/training/trainer.py) the stack is."""
    found = innermost(
        frames, "write_calibration", "save_checkpoint", "measure_reference", "train_iteration", "_run_train_wm"
    )
    final = has_rows(run / "metrics.jsonl", WM_ITERATIONS)
    return {
        "write_calibration": "calibration",
        "save_checkpoint": "final checkpoint" if final else "checkpoint",
        "measure_reference": "u_ref of the final model",
        "train_iteration": "training",
        "_run_train_wm": "set-up or resume",
        None: outside_the_command(frames),
    }[found]


# ----------------------------------------------------------------------------------------------------------------
# train-policy (and the sweep cells)
# ----------------------------------------------------------------------------------------------------------------

POLICY_ITERATIONS = 4
"""Iterations of every ``train-policy`` run here, a sweep's and the pipeline's cells included
(test_interrupted_policy.POLICY): evaluations, candidates and checkpoints at 2 and 4."""
ROW = "policy/loss_surrogate"  # in every iteration row, in no evaluation row


def policy_phases(run: Path = Path(), prefix: str = "") -> tuple[Phase, ...]:
    """The phases of one ``train-policy`` run in the folder's ``run`` (a sweep cell's too), named with ``prefix``."""

    def last_row(out: Path, since: int) -> bool:
        metrics = out / run / "metrics.jsonl"
        return fresh(metrics, since) and has_rows(metrics, POLICY_ITERATIONS, ROW)

    return (
        Phase(f"{prefix}training", lambda out, since: fresh(out / run / "metrics.jsonl", since)),
        Phase(f"{prefix}after a checkpoint", lambda out, since: fresh(out / run / "checkpoint.pt", since)),
        Phase(f"{prefix}final evaluation", last_row),
        Phase(f"{prefix}export", lambda out, since: fresh(out / run / "selection.json", since)),  # written first
    )


def policy_stage(frames: list[str], run: Path) -> str | None:
    """Where in ``train_policy`` (mopo/policy/train.py) the stack is, None if it is not in it."""
    found = innermost(
        frames, "_export_selected", "_evaluate", "_evaluate_and_checkpoint", "learn", "_train_policy_locked"
    )
    final = "final " if has_rows(run / "metrics.jsonl", POLICY_ITERATIONS, ROW) else ""
    return {
        "_export_selected": "export",
        "_evaluate": f"{final}evaluation",
        "_evaluate_and_checkpoint": f"{final}checkpoint",
        "learn": "training",
        "_train_policy_locked": "set-up or resume",
        None: None,
    }[found]


def classify_train_policy(frames: list[str], run: Path) -> str:
    return policy_stage(frames, run) or (
        "set-up or resume" if "train_policy" in frames else outside_the_command(frames)
    )


# ----------------------------------------------------------------------------------------------------------------
# sweep
# ----------------------------------------------------------------------------------------------------------------

CELLS = (Path("cells") / "lambda_0_seed_0", Path("cells") / "lambda_2_seed_0")


def cell_phases(cell: Path, prefix: str) -> tuple[Phase, ...]:
    """A sweep cell in the folder's ``cell``: its ``train-policy`` run, then its final evaluation."""
    done = cell / "exported" / "policy.json"  # the export's last file
    final = Phase(f"{prefix}final evaluation (mopo evaluate)", lambda out, since: fresh(out / done, since))
    return (*policy_phases(cell, prefix), final)


def cell_stage(frames: list[str], cell: Path) -> str:
    """Where in a sweep cell (mopo/experiments/sweep.py ``run_cell``) the stack is."""
    if "evaluate_policy" in frames:
        return "final evaluation (mopo evaluate)"
    return policy_stage(frames, cell) or ("set-up or resume" if "train_policy" in frames else "record")


def classify_sweep(frames: list[str], sweep_dir: Path, cells: tuple[Path, ...] = CELLS) -> str:
    if "write_sweep_report" in frames:
        return "report"
    if "with_yardsticks" in frames:
        return "yardsticks (the behaviour policy evaluated)"
    if "run_cell" not in frames:
        return "set-up" if "run_sweep" in frames else outside_the_command(frames)
    index = next((i for i, cell in enumerate(cells) if not (sweep_dir / cell / "cell.json").exists()), 0)
    prefix = f"cell {index + 1} " if len(cells) > 1 else "cell "
    return prefix + cell_stage(frames, sweep_dir / cells[index])


def sweep_end_phases(last_cell: Path, sweep_dir: Path = Path(), prefix: str = "") -> tuple[Phase, ...]:
    """What a sweep in the folder's ``sweep_dir`` does after its cells (mopo/experiments/sweep.py ``sweep_result``):
    the yardsticks (the collection's behaviour policy evaluated as each cell's policy was, into ``behaviour/``), then
    the report.

    The yardsticks begin once this run's sweep started (its ``sweep.json``) and the last cell (in the folder's
    ``last_cell``) has its record: as that record is written, or at once in a rerun that reads every cell back (which
    redoes the yardsticks a kill cut short, and writes no record a ``fresh`` test could see)."""

    def yardsticks(out: Path, since: int) -> bool:
        return fresh(out / sweep_dir / "sweep.json", since) and (out / last_cell / "cell.json").exists()

    return (
        Phase(f"{prefix}yardsticks", yardsticks),
        Phase(f"{prefix}report", lambda out, since: fresh(out / sweep_dir / "sweep.csv", since)),  # its first file
    )


SWEEP_PHASES = (
    Phase("set-up", lambda out, since: True),
    *(phase for index, cell in enumerate(CELLS) for phase in cell_phases(cell, f"cell {index + 1} ")),
    *sweep_end_phases(CELLS[-1]),
)


# ----------------------------------------------------------------------------------------------------------------
# pipeline
# ----------------------------------------------------------------------------------------------------------------

PIPELINE_CELL = Path("sweep") / "cells" / "lambda_1_seed_0"
SWEEP_REPORT_DONE = Path("sweep") / "episodes_over_iterations.png"
"""The sweep report's last file (mopo/reports/report.py ``write_sweep_report``): the diagnostics begin then."""
PIPELINE_PHASES = (
    Phase("set-up", lambda out, since: True),
    Phase("collect", lambda out, since: fresh(out / "collect", since)),
    Phase("world model", lambda out, since: fresh(out / "world_model" / "metrics.jsonl", since)),
    Phase(
        "baseline world model and comparison",
        lambda out, since: fresh(out / "world_model_baseline" / "metrics.jsonl", since),
    ),
    Phase("world-model evaluation", lambda out, since: fresh(out / "compare" / "compare.json", since)),  # last
    Phase("sweep set-up", lambda out, since: fresh(out / "sweep" / "sweep.json", since)),  # the sweep's first file
    *cell_phases(PIPELINE_CELL, "sweep "),
    *sweep_end_phases(PIPELINE_CELL, Path("sweep"), "sweep "),
    Phase("diagnostics", lambda out, since: fresh(out / SWEEP_REPORT_DONE, since)),
    Phase("report", lambda out, since: fresh(out / "diagnostics" / "diagnostics.json", since)),  # its last file
)
PIPELINE_STAGES = {
    "_collect_stage": "collect",
    "_world_model_stage": "world model",
    "_compare_stage": "baseline world model and comparison",
    "evaluate_runs": "world-model evaluation",
    "run_diagnostics": "diagnostics",
    "write_report": "report",
}


def classify_pipeline(frames: list[str], out: Path) -> str:
    """The stage run_pipeline (mopo/experiments/pipeline.py) is in: the function it called that is on the stack."""
    if "run_pipeline" not in frames:
        return outside_the_command(frames)
    inside = frames[: frames.index("run_pipeline")]  # innermost first: the stage is the last of them
    stage = inside[-1] if inside else None
    if stage == "_sweep_stage":
        return f"sweep {classify_sweep(frames, out / 'sweep', (PIPELINE_CELL.relative_to('sweep'),))}"
    return PIPELINE_STAGES.get(stage or "", "bookkeeping")


PIPELINE_TIMED_STAGES = ("collect", "world_model", "compare", "world_model_eval", "sweep", "diagnostics")
"""The stages of a ``backend: local`` pipeline with a time in ``timings.json`` (mopo/experiments/pipeline.py)."""
PIPELINE_RULES = Rules(
    files={
        "timings.json": "seconds per stage, wall-clock readings",
        "events.out.tfevents.*": "TensorBoard events (the sweep cell's): wall times inside, and the file name holds "
        "the start time, host and PID, so every resumed run writes a file of its own; the same numbers are in "
        "metrics.jsonl, which is compared",
        "rsl_rl.log": "rsl-rl's console log: iteration times, and each resumed run appends its own header",
        "rsl_rl/git/*.diff": "rsl-rl's record of the git status of the code's checkout as each (re)started run "
        "found it (found from rsl-rl's own files: a virtual environment inside a checkout records that checkout, "
        "whose untracked files may change between two runs), not a result",
    },
    lines={
        r"^Made \d{4}-\d\d-\d\dT": "the report's creation time",
        rf"^\| ({'|'.join(PIPELINE_TIMED_STAGES)}) \| \d+ \|$": "the rows of 'Time per stage (when it last ran)': "
        "wall-clock readings, and a stage killed after its work was complete but before its time was recorded has "
        "none (its rerun finds nothing to do), so which rows there are depends on where the kills fell",
    },
    keys={
        r"^status$": "what the last invocation did with a comparison cell (trained, evaluated, or read back when an "
        "earlier, killed invocation had finished it), not its result"
    },
)


# ----------------------------------------------------------------------------------------------------------------
# the tests
# ----------------------------------------------------------------------------------------------------------------


def killed_anywhere(launcher: Launcher, command: Command, tmp_path: Path) -> None:
    """An uninterrupted run of ``command``, then its killed runs (``MOPO_KILLS`` kill points)."""
    reference, durations = uninterrupted(launcher, command, tmp_path / "uninterrupted.log")
    kill_anywhere(launcher, command, reference, durations, kills_for(command.name), SEED, tmp_path)


def write_artifacts(folder: Path, seconds: float, flip: bool) -> None:
    """A checkpoint, metric rows, a CSV and a Markdown table, with wall-clock readings of ``seconds``."""
    folder.mkdir()
    weights = torch.tensor([0.25, -1.0])
    if flip:
        weights.view(torch.int32)[0] ^= 1  # the last bit of the mantissa
    torch.save({"model": {"weight": weights}, "counters": {"elapsed_seconds": seconds}}, folder / "checkpoint.pt")
    (folder / "metrics.jsonl").write_text(json.dumps({"step": 1, "loss": 0.5, "policy/update_time_s": seconds}) + "\n")
    (folder / "cells.csv").write_text(f"variant,rmse,wall_s\nwm,1.35,{seconds}\n")
    (folder / "report.md").write_text(
        f"| variant | RMSE | total wall [s] |\n|---|---|---|\n| wm | 1.35 | {seconds} |\n"
    )


def test_the_comparison_sees_one_bit_and_no_wall_clock_reading(tmp_path: Path) -> None:
    write_artifacts(tmp_path / "uninterrupted", 1.0, flip=False)
    write_artifacts(tmp_path / "same", 9.0, flip=False)
    write_artifacts(tmp_path / "flipped", 9.0, flip=True)
    assert differences(tmp_path / "uninterrupted", tmp_path / "same", Rules()) == []
    assert differences(tmp_path / "uninterrupted", tmp_path / "flipped", Rules()) == [
        "checkpoint.pt: .model.weight: the tensors differ"
    ]


@pytest.mark.slow
def test_train_wm_killed_anywhere_ends_bit_identical(launcher: Launcher, linear_data: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    args = ["train-wm", f"data.path={linear_data}", f"run_dir={run}", *WM_ARGS]
    killed_anywhere(launcher, Command("train-wm", args, WM_PHASES, classify_train_wm, run), tmp_path)


@pytest.mark.slow
def test_train_policy_killed_anywhere_ends_bit_identical(launcher: Launcher, wm_run: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    args = ["train-policy", *policy_overrides(wm_run, run)]
    phases = (Phase("set-up", lambda out, since: True), *policy_phases())
    killed_anywhere(launcher, Command("train-policy", args, phases, classify_train_policy, run), tmp_path)


@pytest.fixture(scope="module")
def sweep(
    launcher: Launcher, wm_run: Path, tmp_path_factory: pytest.TempPathFactory
) -> tuple[Command, Path, list[float]]:
    """The λ ∈ {0, 2} sweep of test_interrupted_policy.py, run once uninterrupted: the command, where its folder
    went, its phases' seconds."""
    run = tmp_path_factory.mktemp("sweep") / "run"
    command = Command("sweep", ["sweep", *sweep_overrides(wm_run, run)], SWEEP_PHASES, classify_sweep, run)
    return (command, *uninterrupted(launcher, command, run.with_name("uninterrupted.log")))


@pytest.mark.slow
def test_sweep_killed_anywhere_gives_the_same_tables(launcher: Launcher, sweep, tmp_path: Path) -> None:
    command, reference, durations = sweep
    kill_anywhere(launcher, command, reference, durations, kills_for(command.name), SEED, tmp_path)


@pytest.mark.slow
def test_pipeline_killed_anywhere_gives_the_same_tables(launcher: Launcher, tmp_path: Path) -> None:
    kills_for("pipeline")  # skips the uninterrupted run too when there are no kill points
    args = _tiny_pipeline(tmp_path)
    sweep_config = yaml.safe_load((tmp_path / "sweep.yaml").read_text())
    one_cell = {"lambdas": [1.0], "iterations": POLICY_ITERATIONS, "torch_threads": 1}  # the cell's phases' count
    (tmp_path / "sweep.yaml").write_text(yaml.safe_dump({**sweep_config, **one_cell}))
    command = Command("pipeline", args, PIPELINE_PHASES, classify_pipeline, tmp_path / "out", PIPELINE_RULES)
    killed_anywhere(launcher, command, tmp_path)


def kill_the_worker(cell: Path, ready: Callable[[], bool], killed: list[int]) -> None:
    """Waits until ``ready``, then SIGKILLs the process holding ``cell``'s lock, a Ray worker (its PID is the lock
    file's record); appends the PID to ``killed``."""
    deadline = time.monotonic() + 600
    while not (ready() and (cell / ".lock").exists()) and time.monotonic() < deadline:
        time.sleep(0.005)
    pid = int((cell / ".lock").read_text().split()[0])
    process_title = Path(f"/proc/{pid}/cmdline").read_bytes()
    assert pid != os.getpid() and process_title.startswith(b"ray::"), process_title
    os.kill(pid, signal.SIGKILL)
    killed.append(pid)


@pytest.mark.slow
def test_a_ray_worker_killed_mid_cell_is_retried_and_gives_the_same_csv(
    sweep, wm_run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    ray = pytest.importorskip("ray")
    _, reference, _ = sweep
    sweep_dir = tmp_path / "ray"
    cell = sweep_dir / CELLS[1]
    killed: list[int] = []
    mid_cell = threading.Thread(
        target=kill_the_worker, args=(cell, lambda: has_rows(cell / "metrics.jsonl", 1, ROW), killed), daemon=True
    )
    monkeypatch.setenv("PYTHONPATH", str(ROOT))  # the workers import this tree's package
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)  # one worker: the retry needs a new one
    try:
        mid_cell.start()
        # The λ = 2 cell alone: its row is the uninterrupted sweep's (every column is the cell's own).
        run_sweep(*load_sweep_config(None, [*sweep_overrides(wm_run, sweep_dir), "lambdas=[2.0]", "backend=ray"]))
    finally:
        ray.shutdown()
    mid_cell.join(timeout=30)
    assert len(killed) == 1, "the worker was not killed"
    assert sweep_rows(sweep_dir) == [row for row in sweep_rows(reference) if float(row["penalty_lambda"]) == 2.0]
    assert iteration_steps(cell) == list(range(1, POLICY_ITERATIONS + 1))  # each iteration logged once
    assert "resume" in torch.load(cell / "checkpoint.pt", weights_only=True)["infos"]  # this tree's train_policy
    report(
        {"command": "sweep backend=ray, its worker killed mid-cell", "kills": 1, "killed_runs": 1, "runs_identical": 1}
    )


@pytest.mark.slow
def test_a_second_train_policy_on_a_folder_in_use_is_refused(launcher: Launcher, wm_run: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    args = ["train-policy", *policy_overrides(wm_run, run)]
    first = launcher.start(args, tmp_path / "first.log")
    try:
        deadline = time.monotonic() + 300
        while not has_rows(run / "metrics.jsonl", 1, ROW):
            assert launcher.returncode(first) is None, (tmp_path / "first.log").read_text()
            assert time.monotonic() < deadline, "no iteration row of the first run"
            time.sleep(0.005)
        second = launcher.start(args, tmp_path / "second.log")
        assert launcher.wait(second, 300) == 2
        assert (tmp_path / "second.log").read_text().splitlines() == [
            f"mopo train-policy: error: {run} is in use by train-policy (process {first}) (lock file {run / '.lock'}); "
            "wait for it to finish or stop it"
        ]
        assert launcher.returncode(first) is None  # undisturbed: still training
    finally:
        os.kill(first, signal.SIGKILL)
        launcher.wait(first, 30)
