"""Imagination throughput: ImaginationEnv env-steps/s against MuJoCo Ant-v5, and achieved FLOP/s against peak.

A paper-size world model with random weights (2 x 256 GRU, 5 heads of [256, 256], termination head) steps N
imagined Ant envs (policy actions uniform in [-1, 1], drawn up front); start histories come from a small real
Ant dataset collected first (rsl-rl PPO in MuJoCo, a few seconds). The model feeds back the ensemble mean
(``--feedback mean``) or every head its own prediction (``--feedback per_head``: E streams through the GRU, as the
shipped ANYmal-D configs do); every row names its feedback. Reported, all from the same run:

- ``env steps/s``: N x steps / time of ``ImaginationEnv.step`` (prediction, reward, uncertainty, termination,
  resets with history encoding, logs), best of ``--repeats`` blocks of ``--steps`` steps;
- ``model steps/s``: the same for ``WorldModel.step`` alone (from the env's rollout state: its streams); its
  achieved FLOP/s is ``ModelFlops.step() x N`` per step (analytic matmul FLOPs, :mod:`worldmodel.model.flops`, all
  streams) as a fraction of this device's matmul peak in the row's precision (best of several large ``torch.mm``;
  ``--precisions fp32 tf32`` gives a block of rows with TF32 off, then one with it on);
- ``resets/step``: envs reset per step. Untouched random weights drift out of the data's range within a few
  steps, so about a sixth of the envs reset (and encode a 31-step history) every step; the ``calm`` rows scale the
  last head layer by 0.01 (same compute, predictions stay near the data, like a trained model's), so resets are
  mostly the time-outs at the 160-step horizon;
- MuJoCo ``Ant-v5`` single-threaded steps/s (random actions, reset at episode end).

    python benchmarks/imagination_throughput.py                 # ~1 min on 2 CPU cores
    python benchmarks/imagination_throughput.py --sizes 256 1024 4096 16384 --feedback per_head
    python benchmarks/imagination_throughput.py --device cuda --sizes 4096 16384
    python benchmarks/imagination_throughput.py --weights calm --compile-step   # eager and torch.compile rows
"""

from __future__ import annotations

import argparse
import copy
import itertools
import tempfile
import time
from pathlib import Path
from typing import get_args

import gymnasium
import torch
from timing import PRECISIONS, add_precisions, best_time, matmul_peak, set_precision

from envs import make_task
from envs.collection.collect import CollectConfig, collect
from mopo.imagination.config import ImaginationConfig
from mopo.imagination.env import ImaginationEnv
from worldmodel.data.dataset import TrajectoryDataset
from worldmodel.data.normalizer import Normalizer
from worldmodel.data.windows import WindowData, split_segments
from worldmodel.model.flops import ModelFlops
from worldmodel.model.network import Feedback, ModelConfig, WorldModel
from worldmodel.run.checkpoint import LoadedWorldModel


def mujoco_steps_per_second(steps: int) -> float:
    """Single-threaded Ant-v5 steps/s with random actions."""
    env = gymnasium.make("Ant-v5")
    env.reset(seed=0)
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(steps)]
    start = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    elapsed = time.perf_counter() - start
    env.close()
    return steps / elapsed


def measure(env: ImaginationEnv, steps: int, repeats: int) -> tuple[float, float, float]:
    """Seconds per ``env.step`` and per bare ``WorldModel.step`` from the env's rollout state (best block), and envs
    reset per step."""
    device = env.device
    generator = torch.Generator(device=device).manual_seed(0)
    actions = torch.rand(64, env.num_envs, env.num_actions, device=device, generator=generator) * 2 - 1
    calls = [0]

    def env_step() -> None:
        env.step(actions[calls[0] % len(actions)])
        calls[0] += 1

    best_time(env_step, device, 5, 1)  # warm-up
    resets_before, calls_before = sum(env.termination_counts().values()), calls[0]
    env_time = best_time(env_step, device, steps, repeats)
    resets = (sum(env.termination_counts().values()) - resets_before) / (calls[0] - calls_before)
    state = env.normalizer.normalize_states(env.state)
    action = env.normalizer.normalize_actions(actions[0])
    with torch.no_grad():  # the rollout state feeds its own streams (E x N with per_head) and ignores ``state`` then
        model_time = best_time(lambda: env.rollout.predict(state, action), device, steps, repeats)
    return env_time, model_time, resets


def build(data_dir: Path, device: torch.device, feedback: str) -> tuple[LoadedWorldModel, WindowData]:
    config = CollectConfig(
        num_envs=8, iterations=2, num_steps_per_env=128, max_segment_length=256, tensorboard=False, seed=0
    )
    dataset = TrajectoryDataset.open(Path(collect(config, data_dir)["dataset"]))
    train_ids, _ = split_segments(dataset.num_segments, 0.1, 0)
    normalizer = Normalizer.fit(dataset, train_ids, "passthrough")
    windows = WindowData(dataset, train_ids, normalizer, 32, 32, 32, device)
    meta = dataset.meta
    torch.manual_seed(0)
    model = WorldModel(
        ModelConfig(feedback=feedback), meta.state_dim, meta.action_dim, meta.contact_dim, meta.has_termination
    )
    return LoadedWorldModel(model.eval(), normalizer, meta, {}, Path("random-weights")), windows


def _peak(device: torch.device, precision: str, size: int) -> float:
    """The matmul peak in ``precision``."""
    set_precision(precision)
    return matmul_peak(device, size, 8)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1024, 4096], help="numbers of envs N")
    parser.add_argument("--steps", type=int, default=10, help="steps per timed block")
    parser.add_argument("--repeats", type=int, default=3, help="timed blocks (best is reported)")
    parser.add_argument("--threads", type=int, default=2, help="torch.set_num_threads (CPU)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--feedback", choices=get_args(Feedback), default="mean", help="ModelConfig.feedback")
    parser.add_argument("--mujoco-steps", type=int, default=2000)
    parser.add_argument("--peak-size", type=int, default=4096, help="size of the matmul peak probe")
    parser.add_argument("--weights", nargs="+", choices=["random", "calm"], default=["random", "calm"])
    parser.add_argument(
        "--compile-step", action="store_true", help="also time imagination.compile_step=true beside each eager row"
    )
    add_precisions(parser)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    task = make_task("ant")

    with tempfile.TemporaryDirectory() as tmp:
        world_model, windows = build(Path(tmp), device, args.feedback)
        torch.set_num_threads(args.threads)  # the collector sets its own thread count
        peaks = {precision: _peak(device, precision, args.peak_size) for precision in args.precisions}
        mujoco = mujoco_steps_per_second(args.mujoco_steps)
        flops = ModelFlops.of(world_model.model).step()
        threads = torch.get_num_threads()
        peak_text = ", ".join(f"{PRECISIONS[p]} {peak / 1e9:,.1f}" for p, peak in peaks.items())
        print(f"device {device}, torch threads {threads}, matmul peak [GFLOP/s]: {peak_text}")
        print(f"MuJoCo Ant-v5 single-threaded: {mujoco:,.0f} steps/s; world-model step: {flops / 1e6:.2f} MFLOP/env")
        print()
        columns = ["precision", "feedback", "weights", "step", "N", "env steps/s", "model steps/s", "model GFLOP/s"]
        columns += ["% of peak", "resets/step", "x MuJoCo", "env steps/s vs eager"]
        print("| " + " | ".join(columns) + " |")
        print("|---" * len(columns) + "|")
        calm = copy.deepcopy(world_model)
        with torch.no_grad():
            calm.model.head[-1].weight.mul_(0.01)
            calm.model.head[-1].bias.mul_(0.01)
        models = {"random": world_model, "calm": calm}
        modes = [False, True] if args.compile_step else [False]
        for precision, label, n in itertools.product(args.precisions, args.weights, args.sizes):
            set_precision(precision)
            eager_time = None
            for compiled in modes:
                config = ImaginationConfig(num_envs=n, device=str(device), seed=0, compile_step=compiled)
                env = ImaginationEnv(config, models[label], task, windows)
                env_time, model_time, resets = measure(env, args.steps, args.repeats)
                eager_time = eager_time or env_time
                achieved = flops * n / model_time
                print(
                    f"| {precision} | {args.feedback} | {label} | {'compiled' if compiled else 'eager'} | {n} "
                    f"| {n / env_time:,.0f} | {n / model_time:,.0f} | {achieved / 1e9:,.1f} "
                    f"| {achieved / peaks[precision]:.0%} | {resets:.1f} | {n / env_time / mujoco:.1f} "
                    f"| {eager_time / env_time:.2f} |"
                )


if __name__ == "__main__":
    main()
