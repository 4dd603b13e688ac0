"""Imagination throughput: ImaginationEnv env-steps/s against MuJoCo Ant-v5, and achieved FLOP/s against peak.

A paper-size world model with random weights (2 x 256 GRU, 5 heads of [256, 256], termination head) steps N
imagined Ant envs (policy actions uniform in [-1, 1], drawn up front); start histories come from a small real
Ant dataset collected first (rsl-rl PPO in MuJoCo, a few seconds). Reported, all from the same run:

- ``env steps/s``: N x steps / time of ``ImaginationEnv.step`` (prediction, reward, uncertainty, termination,
  resets with history encoding, logs), best of ``--repeats`` blocks of ``--steps`` steps;
- ``model steps/s``: the same for ``WorldModel.step`` alone; its achieved FLOP/s is ``ModelFlops.step() x N``
  per step (analytic matmul FLOPs, :mod:`worldmodel.flops`) as a fraction of this machine's fp32 matmul peak
  (best of several large ``torch.mm``);
- ``resets/step``: envs reset per step. Untouched random weights drift out of the data's range within a few
  steps, so about a sixth of the envs reset (and encode a 31-step history) every step; the ``calm`` rows scale the
  last head layer by 0.01 (same compute, predictions stay near the data, like a trained model's), so resets are
  mostly the time-outs at the 160-step horizon;
- MuJoCo ``Ant-v5`` single-threaded steps/s (random actions, reset at episode end).

    python benchmarks/imagination_throughput.py                 # ~1 min on 2 CPU cores
    python benchmarks/imagination_throughput.py --device cuda --sizes 4096 16384
"""

from __future__ import annotations

import argparse
import copy
import itertools
import tempfile
import time
from pathlib import Path

import gymnasium
import torch

from envs import make_task
from envs.collect import CollectConfig, collect
from mopo.imagination import ImaginationEnv
from mopo.imagination_config import ImaginationConfig
from worldmodel.checkpoint import LoadedWorldModel
from worldmodel.data import WindowData, split_segments
from worldmodel.dataset import TrajectoryDataset
from worldmodel.flops import ModelFlops
from worldmodel.model import ModelConfig, WorldModel
from worldmodel.normalizer import Normalizer


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def matmul_peak(device: torch.device, size: int = 4096, repeats: int = 8) -> float:
    """Best fp32 FLOP/s of ``size x size`` matrix products."""
    a, b = torch.randn(size, size, device=device), torch.randn(size, size, device=device)
    a @ b
    best = float("inf")
    for _ in range(repeats):
        _sync(device)
        start = time.perf_counter()
        a @ b
        _sync(device)
        best = min(best, time.perf_counter() - start)
    return 2 * size**3 / best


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


def best_time(fn, device: torch.device, steps: int, repeats: int) -> float:
    """Best seconds per call over ``repeats`` blocks of ``steps`` calls."""
    best = float("inf")
    for _ in range(repeats):
        _sync(device)
        start = time.perf_counter()
        for _ in range(steps):
            fn()
        _sync(device)
        best = min(best, (time.perf_counter() - start) / steps)
    return best


def measure(env: ImaginationEnv, steps: int, repeats: int) -> tuple[float, float, float]:
    """Seconds per ``env.step`` and per bare ``WorldModel.step`` (best block), and envs reset per step."""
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
    with torch.no_grad():
        model_time = best_time(lambda: env.model.step(env.hidden, state, action), device, steps, repeats)
    return env_time, model_time, resets


def build(data_dir: Path, device: torch.device) -> tuple[LoadedWorldModel, WindowData]:
    config = CollectConfig(
        num_envs=8, iterations=2, num_steps_per_env=128, max_segment_length=256, tensorboard=False, seed=0
    )
    dataset = TrajectoryDataset.open(Path(collect(config, data_dir)["dataset"]))
    train_ids, _ = split_segments(dataset.num_segments, 0.1, 0)
    normalizer = Normalizer.fit(dataset, train_ids, "passthrough")
    windows = WindowData(dataset, train_ids, normalizer, 32, 32, 32, device)
    meta = dataset.meta
    torch.manual_seed(0)
    model = WorldModel(ModelConfig(), meta.state_dim, meta.action_dim, meta.contact_dim, meta.has_termination)
    return LoadedWorldModel(model.eval(), normalizer, meta, {}, Path("random-weights")), windows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1024, 4096], help="numbers of envs N")
    parser.add_argument("--steps", type=int, default=10, help="steps per timed block")
    parser.add_argument("--repeats", type=int, default=3, help="timed blocks (best is reported)")
    parser.add_argument("--threads", type=int, default=2, help="torch.set_num_threads (CPU)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--mujoco-steps", type=int, default=2000)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    task = make_task("ant")

    with tempfile.TemporaryDirectory() as tmp:
        world_model, windows = build(Path(tmp), device)
        torch.set_num_threads(args.threads)  # the collector sets its own thread count
        peak = matmul_peak(device)
        mujoco = mujoco_steps_per_second(args.mujoco_steps)
        flops = ModelFlops.of(world_model.model).step()
        print(f"device {device}, torch threads {torch.get_num_threads()}, fp32 matmul peak {peak / 1e9:.1f} GFLOP/s")
        print(f"MuJoCo Ant-v5 single-threaded: {mujoco:,.0f} steps/s; world-model step: {flops / 1e6:.2f} MFLOP/env")
        print()
        print("| weights | N | env steps/s | model steps/s | model GFLOP/s | of peak | resets/step | x MuJoCo |")
        print("|---|---|---|---|---|---|---|---|")
        calm = copy.deepcopy(world_model)
        with torch.no_grad():
            calm.model.head[-1].weight.mul_(0.01)
            calm.model.head[-1].bias.mul_(0.01)
        for (label, loaded), n in itertools.product((("random", world_model), ("calm", calm)), args.sizes):
            env = ImaginationEnv(ImaginationConfig(num_envs=n, device=str(device), seed=0), loaded, task, windows)
            env_time, model_time, resets = measure(env, args.steps, args.repeats)
            achieved = flops * n / model_time
            print(
                f"| {label} | {n} | {n / env_time:,.0f} | {n / model_time:,.0f} | {achieved / 1e9:.1f} | "
                f"{achieved / peak:.0%} | {resets:.1f} | {n / env_time / mujoco:.1f} |"
            )


if __name__ == "__main__":
    main()
