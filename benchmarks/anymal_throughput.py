"""ANYmal-D simulator throughput: ``mujoco.rollout`` (BatchedSim) against a Python loop over MjData, same states.

Three ways to advance N envs by one policy step (4 physics steps, PD targets held), from the same reset states
with the same random actions:

- ``python_loop``: for each env, ``mj_step`` x 4 on its own ``MjData`` (what a gymnasium-per-env loop does at
  best, without any gymnasium overhead);
- ``rollout_1t`` / ``rollout_Nt``: :class:`envs.sim.batched_sim.BatchedSim` (one ``mujoco.rollout`` call per step),
  on 1 and on ``--threads`` threads;
- ``vec_env``: the full :class:`envs.sim.batched_sim.BatchedVecEnv` step (rollout + state extraction + the torch
  reward + context + resets), as the collector uses it.

Usage::

    python benchmarks/anymal_throughput.py --num-envs 256 --steps 200 --threads 2

Prints a Markdown table of policy env-steps per second.
"""

from __future__ import annotations

import argparse
import platform
import time

import mujoco
import numpy as np
import torch

from envs import make_task
from envs.sim.batched_sim import BatchedSim
from envs.sim.make import make_vec_env


def python_loop(task, qpos: np.ndarray, qvel: np.ndarray, ctrls: np.ndarray) -> float:
    """Env-steps/s of a Python loop over one MjData per env."""
    datas = [mujoco.MjData(task.model) for _ in range(len(qpos))]
    for data, q, v in zip(datas, qpos, qvel, strict=True):
        data.qpos[:], data.qvel[:] = q, v
    start = time.perf_counter()
    for ctrl in ctrls:
        for data, c in zip(datas, ctrl, strict=True):
            data.ctrl[:] = c
            for _ in range(task.decimation):
                mujoco.mj_step(task.model, data)
    return ctrls.shape[0] * ctrls.shape[1] / (time.perf_counter() - start)


def batched(task, qpos: np.ndarray, qvel: np.ndarray, ctrls: np.ndarray, threads: int) -> float:
    """Env-steps/s of BatchedSim (one mujoco.rollout call per policy step)."""
    sim = BatchedSim(task.model, len(qpos), task.decimation, num_threads=threads)
    sim.set(np.arange(len(qpos)), qpos, qvel)
    start = time.perf_counter()
    for ctrl in ctrls:
        sim.step(ctrl)
    rate = ctrls.shape[0] * ctrls.shape[1] / (time.perf_counter() - start)
    sim.close()
    return rate


def vec_env(task, num_envs: int, actions: np.ndarray, threads: int) -> float:
    """Env-steps/s of the full BatchedVecEnv step."""
    env = make_vec_env(task, num_envs, seed=0, num_threads=threads)
    tensors = torch.as_tensor(actions, dtype=torch.float32)
    start = time.perf_counter()
    for action in tensors:
        env.step(action)
    rate = actions.shape[0] * num_envs / (time.perf_counter() - start)
    env.close()
    return rate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--num-envs", type=int, default=256)
    parser.add_argument("--steps", type=int, default=200, help="policy steps per measurement")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    task = make_task("anymal")
    rng = np.random.default_rng(args.seed)
    qpos, qvel = task.physics_reset(rng, args.num_envs)
    actions = rng.normal(0.0, 0.5, (args.steps, args.num_envs, task.action_dim))
    ctrls = task.physics_control(actions)
    rows = {
        "python_loop": python_loop(task, qpos, qvel, ctrls),
        "rollout_1t": batched(task, qpos, qvel, ctrls, 1),
        f"rollout_{args.threads}t": batched(task, qpos, qvel, ctrls, args.threads),
        f"vec_env_{args.threads}t": vec_env(task, args.num_envs, actions, args.threads),
    }
    print(f"ANYmal-D, {args.num_envs} envs x {args.steps} policy steps (4 physics steps each), {platform.processor()}")
    print(f"mujoco {mujoco.__version__}, {len(__import__('os').sched_getaffinity(0))} CPUs available")
    print("| method | env-steps/s | physics steps/s | vs python_loop |")
    print("|---|---|---|---|")
    base = rows["python_loop"]
    for name, rate in rows.items():
        print(f"| {name} | {rate:,.0f} | {rate * task.decimation:,.0f} | {rate / base:.2f}x |")


if __name__ == "__main__":
    main()
