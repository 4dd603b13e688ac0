"""The GPU benchmark suite in one command: imagination, world-model training and the MOPO-PPO iteration at the
paper's sizes with TF32 off and on, and the paper-scale world model trained for a fixed number of iterations, as
one Markdown table (printed, and ``gpu_suite.md``) and one JSON file (``gpu_suite.json``) in ``--out``.

    bash benchmarks/gpu_suite.sh                                            # a CUDA machine, paper sizes
    bash benchmarks/gpu_suite.sh --dataset runs/collect/anymal_paper/dataset    # on the paper's data
    python benchmarks/gpu_suite.py --tiny --device cpu --out /tmp/suite     # any CPU, tiny sizes, seconds

Every step runs a script of ``benchmarks/`` (or a ``mopo`` command) in a process of its own, as a user would, each
script timing both precisions in one run (``--precisions fp32 tf32``: every ratio is between rows of one run), its
output in ``<out>/logs/<step>.log``: ``wm_iterations.py`` (``configs/anymal/wm.yaml`` with fixed-32 truncation for
``wm_iterations`` main iterations), ``imagination_throughput.py`` (ANYmal-D's per-head feedback, calm weights),
``wm_throughput.py`` (the paper model, ensemble and per-head) and ``ppo_iteration.py`` (``configs/anymal/mopo.yaml``
in the fp32 world model trained first, and rsl-rl's PPO on the batched MuJoCo ANYmal-D simulator at the same N; its
split of each iteration is a second table under the first). Without ``--dataset`` the quick ANYmal-D collection of
``configs/anymal/collect.yaml`` is made first (about 100k transitions; the world model's speed does not depend on
the data's size). A step that fails is a row of the table that says so, the others go on, and the suite then exits
with 1.
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch

ROOT = Path(__file__).resolve().parents[1]
BENCHMARKS = ROOT / "benchmarks"
PRECISIONS = {"TF32 off": "fp32", "TF32 on": "tf32"}
"""The table's precision columns, by the precision names of the scripts' ``--precisions``."""
PPO_LOOPS = {
    "imagination": "MOPO-PPO iteration (ANYmal-D)",
    "simulator": "rsl-rl PPO iteration (batched MuJoCo ANYmal-D)",
}
"""The table's row of each loop ``ppo_iteration.py`` times, by its ``env`` column."""
PPO_OUTSIDE = "outside step, inference, update [%]"
"""The column of ``ppo_iteration.py`` beside each rate: rollout storage, other collection and logging/other."""


@dataclass(frozen=True)
class Sizes:
    """The sizes of one run of the suite."""

    imagination_envs: tuple[int, ...]
    """Imagined envs N of the imagination benchmark."""
    train_batch: int
    """Windows per training step B."""
    train_history: int
    """History steps of a training window."""
    train_horizons: tuple[int, ...]
    """Forecast steps of the training benchmark, one row each."""
    ppo_envs: tuple[int, ...]
    """Imagined envs N of the PPO iteration."""
    ppo_iterations: int
    """PPO iterations per N and loop (>= 3: the first is dropped as warm-up, the last has no successor to end it)."""
    ppo_steps: int
    """Steps per env of a PPO iteration."""
    wm_iterations: int
    """Iterations of the paper-scale world model (after ``wm_warmup`` single-step and full-horizon ones)."""
    wm_warmup: tuple[int, int]
    """Its bootstrap single-step and full-horizon warm-up iterations."""
    wm_overrides: tuple[str, ...]
    """Overrides of ``configs/anymal/wm.yaml`` (none: the paper's model, batch and validation)."""
    collect_overrides: tuple[str, ...]
    """Overrides of ``configs/anymal/collect.yaml`` when no ``--dataset`` is given."""
    imagination_timing: tuple[str, ...]
    """Timing arguments of ``imagination_throughput.py`` (none: its defaults)."""
    train_timing: tuple[str, ...]
    """Timing arguments of ``wm_throughput.py`` (none: its defaults)."""


PAPER = Sizes(
    imagination_envs=(4096, 8192, 16384),
    train_batch=1024,
    train_history=32,
    train_horizons=(8, 32),
    ppo_envs=(4096, 16384),
    ppo_iterations=4,
    ppo_steps=24,
    wm_iterations=20,
    wm_warmup=(5, 2),
    wm_overrides=(),
    collect_overrides=(),
    imagination_timing=(),
    train_timing=(),
)
TINY = Sizes(
    imagination_envs=(8,),
    train_batch=4,
    train_history=4,
    train_horizons=(2,),
    ppo_envs=(8,),
    ppo_iterations=3,
    ppo_steps=4,
    wm_iterations=3,
    wm_warmup=(1, 1),
    wm_overrides=(
        "data.history=4",
        "data.forecast=4",
        "data.stride=4",
        "truncation.fixed_horizon=4",
        "model.hidden_size=16",
        "model.num_layers=1",
        "model.num_heads=2",
        "model.head_hidden=[16]",
        "optim.batch_size=8",
        "optim.minibatches_per_iteration=2",
        "log.val_windows=8",
    ),
    collect_overrides=("num_envs=8", "iterations=2", "num_steps_per_env=64", "max_segment_length=64", "sim_threads=1"),
    imagination_timing=("--steps", "2", "--repeats", "1", "--peak-size", "128", "--mujoco-steps", "50"),
    train_timing=("--quick", "--peak-size", "128"),
)


def parse_tables(text: str) -> list[dict[str, str]]:
    """The rows of every Markdown table in ``text``, each a dict keyed by its table's header."""
    rows: list[dict[str, str]] = []
    header: list[str] | None = None
    for line in text.splitlines():
        if not line.startswith("|"):
            header = None
            continue
        cells = [cell.strip() for cell in line.strip().strip("|").split("|")]
        if header is None:
            header = cells
        elif not all(set(cell) <= set("-:") for cell in cells):
            rows.append(dict(zip(header, cells, strict=True)))
    return rows


def number(text: str) -> float:
    """``12,345`` -> 12345.0, ``56%`` -> 56.0."""
    return float(text.replace(",", "").rstrip("%").strip())


class Suite:
    """Runs the steps, each a process with its log, and gathers the table's rows and the JSON record."""

    def __init__(self, out: Path) -> None:
        self.out = out
        (out / "logs").mkdir(parents=True, exist_ok=True)
        self.steps: dict[str, dict[str, Any]] = {}
        self.rows: list[dict[str, Any]] = []

    def run(self, name: str, command: list[str]) -> list[dict[str, str]] | None:
        """Runs one step; returns the rows of the tables it printed, None if it failed (recorded)."""
        start, cpu = time.perf_counter(), _children_cpu_seconds()
        done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True)
        log = self.out / "logs" / f"{name}.log"
        log.write_text(f"$ {' '.join(command)}\n{done.stdout}\n{done.stderr}")
        self.steps[name] = {
            "command": command,
            "seconds": time.perf_counter() - start,
            "cpu_seconds": _children_cpu_seconds() - cpu,
            "exit_code": done.returncode,
        }
        if done.returncode != 0:
            self.steps[name]["error"] = (done.stderr.strip().splitlines() or [""])[-1]
            return None
        self.steps[name]["rows"] = parse_tables(done.stdout)
        return self.steps[name]["rows"]

    def row(self, benchmark: str, size: str, unit: str, values: dict[str, str]) -> None:
        """One row of the table: ``values`` by precision."""
        self.rows.append({"benchmark": benchmark, "size": size, "unit": unit, **values})


def _children_cpu_seconds() -> float:
    """CPU seconds (user + system) of the finished child processes so far."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _by_precision(rows: list[dict[str, str]] | None) -> dict[str, list[dict[str, str]] | None]:
    """A step's rows split by their ``precision`` column, by the table's precision columns (None: the step failed)."""
    return {
        column: None if rows is None else [row for row in rows if row["precision"] == precision]
        for column, precision in PRECISIONS.items()
    }


def _cell(rows: list[dict[str, str]] | None, match: dict[str, str], value: str, extra: str | None = None) -> str:
    """A table cell: ``value`` of the row matching ``match`` (and its ``extra`` in brackets), or why there is none."""
    if rows is None:
        return "failed (log)"
    found = [row for row in rows if all(row.get(key) == wanted for key, wanted in match.items())]
    if not found:
        return "no row"
    return found[0][value] + (f" ({found[0][extra]})" if extra else "")


def _ratio(values: dict[str, str]) -> str:
    try:
        return f"{number(values['TF32 on'].split(' (')[0]) / number(values['TF32 off'].split(' (')[0]):.2f}"
    except (ValueError, ZeroDivisionError):
        return ""


def run_suite(sizes: Sizes, out: Path, device: str, threads: int, dataset: str | None) -> dict[str, Any]:
    """Runs every step into ``out``; returns the JSON record (also written to ``out/gpu_suite.json``)."""
    suite = Suite(out)
    common = ["--device", device, "--threads", str(threads), "--precisions", *PRECISIONS.values()]
    if dataset is None:
        dataset = str(out / "collect" / "dataset")
        collect = [sys.executable, "-m", "mopo.cli.main", "collect", "--config", "configs/anymal/collect.yaml"]
        suite.run("collect", [*collect, f"out_dir={out / 'collect'}", "overwrite=true", *sizes.collect_overrides])

    single, full = sizes.wm_warmup
    train = _script("wm_iterations.py", *common, "--dataset", dataset, "--out", str(out / "wm"))
    train += ["--iterations", str(sizes.wm_iterations), "--warmup", str(single), str(full), *sizes.wm_overrides]
    rows = _by_precision(suite.run("world_model", train))
    iterations = str(single + full + sizes.wm_iterations)
    values = {p: _cell(r, {"iterations": iterations}, "s/iteration", "GFLOP/s") for p, r in rows.items()}
    suite.row("world model, paper scale, fixed-32", f"{iterations} iterations", "s/iteration (GFLOP/s)", values)

    imagination = _script("imagination_throughput.py", *common, "--feedback", "per_head", "--weights", "calm")
    imagination += ["--sizes", *map(str, sizes.imagination_envs), *sizes.imagination_timing]
    rows = _by_precision(suite.run("imagination", imagination))
    for n in sizes.imagination_envs:
        values = {p: _cell(r, {"N": str(n)}, "env steps/s", "% of peak") for p, r in rows.items()}
        suite.row("imagination (per-head, calm)", f"N = {n}", "env-steps/s (model % of peak)", values)

    training = _script("wm_throughput.py", *common, "--variants", "ensemble", "per_head")
    training += ["--batches", str(sizes.train_batch), "--history", str(sizes.train_history)]
    training += ["--horizons", *map(str, sizes.train_horizons), *sizes.train_timing]
    rows = _by_precision(suite.run("training", training))
    for variant in ("ensemble", "per_head"):
        for horizon in sizes.train_horizons:
            window = f"{sizes.train_history}+{horizon}"
            match = {"variant": variant, "B": str(sizes.train_batch), "history+horizon": window}
            values = {p: _cell(r, match, "windows/s", "% of mm peak") for p, r in rows.items()}
            suite.row(f"training ({variant})", f"B = {sizes.train_batch}, {window}", "windows/s (% of peak)", values)

    ppo = _script("ppo_iteration.py", *common, "--config", "configs/anymal/mopo.yaml")
    ppo += ["--world-model", str(out / "wm" / "fp32"), "--sizes", *map(str, sizes.ppo_envs)]
    ppo += ["--iterations", str(sizes.ppo_iterations), "--steps", str(sizes.ppo_steps)]
    ppo_rows = suite.run("ppo_iteration", ppo)
    rows = _by_precision(ppo_rows)
    for env, benchmark in PPO_LOOPS.items():
        for n in sizes.ppo_envs:
            match = {"N": str(n), "env": env}
            values = {p: _cell(r, match, "env-steps/s, whole iteration", PPO_OUTSIDE) for p, r in rows.items()}
            suite.row(benchmark, f"N = {n}", "env-steps/s, whole iteration (% outside)", values)

    record = {
        "sizes": asdict(sizes),
        "device": _device_name(device),
        "torch": torch.__version__,
        "cuda": torch.version.cuda,
        "python": platform.python_version(),
        "threads": threads,
        "dataset": dataset,
        "table": [{**row, "on / off": _ratio(row)} for row in suite.rows],
        "ppo_split": ppo_rows or [],
        "steps": suite.steps,
        "failed": sorted(name for name, step in suite.steps.items() if step["exit_code"] != 0),
    }
    (out / "gpu_suite.json").write_text(json.dumps(record, indent=2))
    (out / "gpu_suite.md").write_text(markdown(record))
    return record


def _script(name: str, *arguments: str) -> list[str]:
    """The command line of a script of ``benchmarks/``."""
    return [sys.executable, str(BENCHMARKS / name), *arguments]


def _device_name(device: str) -> str:
    if device.startswith("cuda"):
        return torch.cuda.get_device_name(torch.device(device))
    return f"CPU ({platform.processor() or platform.machine()})"


def markdown(record: dict[str, Any]) -> str:
    """The suite's table, with the device and versions above it and the failed steps below."""
    lines = [
        f"{record['device']}, torch {record['torch']} (CUDA {record['cuda']}), {record['threads']} CPU threads",
        "",
        "| benchmark | size | unit | TF32 off | TF32 on | on / off |",
        "|---|---|---|---|---|---|",
        *[
            f"| {row['benchmark']} | {row['size']} | {row['unit']} | {row['TF32 off']} | {row['TF32 on']} | "
            f"{row['on / off']} |"
            for row in record["table"]
        ],
    ]
    if record["ppo_split"]:  # the iteration's split as ppo_iteration.py printed it, both loops, every N
        header = list(record["ppo_split"][0])
        lines += ["", "PPO iteration split:", "", f"| {' | '.join(header)} |", "|---" * len(header) + "|"]
        lines += [f"| {' | '.join(row[key] for key in header)} |" for row in record["ppo_split"]]
    if record["failed"]:
        lines += ["", f"Failed steps (logs in logs/): {', '.join(record['failed'])}"]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tiny", action="store_true", help="tiny sizes (seconds on a CPU): the suite's own test")
    parser.add_argument("--device", default="cuda", help="cuda[:i] (default), or cpu")
    parser.add_argument("--threads", type=int, default=4, help="torch CPU threads of every step")
    parser.add_argument("--out", default="runs/bench/gpu_suite", help="folder of the logs, runs, table and JSON")
    parser.add_argument("--dataset", help="an ANYmal-D dataset folder (default: collect the quick one first)")
    args = parser.parse_args(argv)
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        message = f"gpu_suite: error: --device {args.device}, but torch sees no CUDA device; use --device cpu"
        print(message, file=sys.stderr)
        return 2
    out = Path(args.out).resolve()
    dataset = str(Path(args.dataset).resolve()) if args.dataset else None
    record = run_suite(TINY if args.tiny else PAPER, out, args.device, args.threads, dataset)
    print(markdown(record), end="")
    print(f"\n{out / 'gpu_suite.json'}")
    return 1 if record["failed"] else 0


if __name__ == "__main__":
    sys.exit(main())
