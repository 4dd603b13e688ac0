"""Collection throughput (transitions/s, PPO updates included) next to raw Ant-v5 stepping, same run.

Usage::

    python benchmarks/collect_throughput.py --iterations 10 --num-envs 16 --steps 64

Prints a Markdown table row: | task | num_envs | transitions | raw steps/s | collect transitions/s | ratio |
"""

from __future__ import annotations

import argparse
import platform
import tempfile
import time

import numpy as np
import torch

from envs import make_task
from envs.collection.collect import CollectConfig, collect
from envs.sim.make import make_env


def raw_steps_per_second(task_name: str, steps: int, seed: int) -> float:
    """Random-action stepping of one gymnasium env (resets included)."""
    task = make_task(task_name)
    env = make_env(task, seed=seed)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1.0, 1.0, size=(steps, task.action_dim))
    start = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="ant")
    parser.add_argument("--iterations", type=int, default=10)
    parser.add_argument("--num-envs", type=int, default=16)
    parser.add_argument("--steps", type=int, default=64, help="num_steps_per_env")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    torch.set_num_threads(1)
    config = CollectConfig(
        task=args.task,
        num_envs=args.num_envs,
        iterations=args.iterations,
        num_steps_per_env=args.steps,
        seed=args.seed,
        tensorboard=False,
    )
    raw = raw_steps_per_second(args.task, config.total_transitions, args.seed)
    with tempfile.TemporaryDirectory() as folder:
        summary = collect(config, folder)
    rate = summary["transitions_per_second"]
    print(
        f"command: python benchmarks/collect_throughput.py --task {args.task} --iterations {args.iterations} "
        f"--num-envs {args.num_envs} --steps {args.steps} --seed {args.seed}"
    )
    print(f"machine: {platform.processor() or platform.machine()}, torch threads 1")
    print("| task | num_envs | transitions | raw steps/s | collect transitions/s | collect / raw |")
    print("|---|---|---|---|---|---|")
    print(f"| {args.task} | {args.num_envs} | {summary['transitions']} | {raw:.0f} | {rate:.0f} | {rate / raw:.2f} |")


if __name__ == "__main__":
    main()
