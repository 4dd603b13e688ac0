"""The simulator side of the policy evaluation: per-env vs batched steppers, env-steps/s measured in one run.

For each task with a batched side (``ant27``, ``halfcheetah``: :class:`~envs.sim.batched_gym.BatchedGymStepper`;
``anymal``: :class:`~envs.sim.batched_sim.BatchedStepper`) N simulators step random actions through the per-env loop
(:class:`~envs.sim.stepping.GymStepper`, or ANYmal's one-env simulators) and through the batched stepper, the two
alternated ``--rounds`` times (median reported). Then ``SimEvaluator.rollout`` of a random MLP policy on the
simulator backend from ``--starts`` start states over ``--horizon`` steps, per env and batched, and whether the two
rollouts are identical (gymnasium tasks: ANYmal's histories need real contacts and commands).

    python benchmarks/sim_stepper_throughput.py                        # ~1 min on one core
    python benchmarks/sim_stepper_throughput.py --tasks ant27 --sizes 32 256 1024
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch

from envs import make_task
from envs.tasks.task import Task
from mopo.evaluation.backends import SimulatorBackend
from mopo.evaluation.sim_evaluator import SimEvalConfig, SimEvaluator
from worldmodel.data.normalizer import Normalizer
from worldmodel.data.windows import Batch


def steps_per_second(backend: SimulatorBackend, task: Task, steps: int) -> float:
    """env-steps/s of ``steps`` random-action steps of every env (terminated envs are stepped again)."""
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, backend.num_envs, task.action_dim))
    active = np.ones(backend.num_envs, dtype=bool)
    start = time.perf_counter()
    for t in range(steps):
        backend.stepper.step(actions[t], active)
    return steps * backend.num_envs / (time.perf_counter() - start)


def identity_normalizer(task: Task) -> Normalizer:
    dims, actions = task.state_dim, task.action_dim
    return Normalizer(torch.zeros(dims), torch.ones(dims), torch.zeros(actions), torch.ones(actions))


def evaluator_seconds(task: Task, starts: int, horizon: int, rounds: int) -> tuple[float, float, bool]:
    """Median seconds of ``SimEvaluator.rollout`` per env and batched, and whether the rollouts are identical."""
    probe = SimulatorBackend(task, starts, identity_normalizer(task), batched=False)
    states = torch.as_tensor(probe.stepper.states, dtype=torch.float32)  # each env's reset state
    probe.close()
    actions = torch.zeros(starts, 3, task.action_dim)
    histories = Batch(states[:, None].repeat(1, 3, 1), actions, None, None, torch.arange(starts))
    torch.manual_seed(0)
    policy = torch.nn.Sequential(
        torch.nn.Linear(task.observation_dim, 64), torch.nn.Tanh(), torch.nn.Linear(64, task.action_dim)
    )
    normalizer = identity_normalizer(task)
    backends = {
        "per_env": SimulatorBackend(task, starts, normalizer, batched=False),
        "batched": SimulatorBackend(task, starts, normalizer, batched=True),
    }
    config = SimEvalConfig(num_starts=starts, horizon=horizon)
    evaluator = SimEvaluator(config, task, normalizer, histories, backends["batched"], backends["per_env"], None)
    seconds: dict[str, list[float]] = {key: [] for key in backends}
    rollouts = {}
    for _ in range(rounds):
        for key, backend in backends.items():
            start = time.perf_counter()
            rollouts[key] = evaluator.rollout(backend, policy)
            seconds[key].append(time.perf_counter() - start)
    same = torch.equal(rollouts["per_env"].states, rollouts["batched"].states) and torch.equal(
        rollouts["per_env"].rewards, rollouts["batched"].rewards
    )
    return statistics.median(seconds["per_env"]), statistics.median(seconds["batched"]), same


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=["ant27", "halfcheetah", "anymal"])
    parser.add_argument("--sizes", type=int, nargs="+", default=[32, 256], help="numbers of simulators N")
    parser.add_argument("--steps", type=int, default=20, help="steps per timed round")
    parser.add_argument("--rounds", type=int, default=5, help="alternated rounds (median reported)")
    parser.add_argument("--starts", type=int, default=32, help="start states of the evaluator rollout")
    parser.add_argument("--horizon", type=int, default=160, help="steps of the evaluator rollout")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(f"torch threads {torch.get_num_threads()}, median of {args.rounds} alternated rounds")
    print("| task | N | per-env env-steps/s | batched env-steps/s | batched / per-env |")
    print("|---|---|---|---|---|")
    for name in args.tasks:
        task = make_task(name)
        for n in args.sizes:
            backends = {key: SimulatorBackend(task, n, identity_normalizer(task), batched=key) for key in (False, True)}
            rates: dict[bool, list[float]] = {False: [], True: []}
            for _ in range(args.rounds):
                for key, backend in backends.items():
                    rates[key].append(steps_per_second(backend, task, args.steps))
            per_env, batched = statistics.median(rates[False]), statistics.median(rates[True])
            print(f"| {name} | {n} | {per_env:,.0f} | {batched:,.0f} | {batched / per_env:.2f} |")
            for backend in backends.values():
                backend.close()
    print()
    rollout = f"SimEvaluator.rollout, {args.starts} starts x {args.horizon} steps"
    print(f"| task | {rollout} | per-env s | batched s | ratio |")
    print("|---|---|---|---|---|")
    for name in args.tasks:
        task = make_task(name)
        if task.contact_dim:  # its start histories need real contacts and commands: the evaluator tests cover it
            continue
        per_env, batched, same = evaluator_seconds(task, args.starts, args.horizon, 3)
        print(f"| {name} | identical: {same} | {per_env:.2f} | {batched:.2f} | {per_env / batched:.2f} |")


if __name__ == "__main__":
    main()
