"""One MOPO-PPO iteration split into its parts, beside rsl-rl's own PPO on the simulator at the same N.

At each N, trains a few real MOPO-PPO iterations in a trained world model (``mopo.policy.train.train_policy``) and,
as the reference, the same PPO (the same ``MopoRunner``, networks, PPO settings, N, steps per env and seed) on the
task's vectorized simulator (``envs.sim.make.make_vec_env``: the batched MuJoCo simulator for ANYmal-D, the one
``mopo collect`` trains PPO on). Both are timed by :mod:`mopo.policy.iteration_timing`: a wrapper env times
``step`` (the imagination step, or the simulator's), a ``MopoPPO`` subclass times ``act`` (policy inference),
``process_env_step`` (rollout storage) and the update (``compute_returns`` + ``update``); the rest of the rollout
(rsl-rl's NaN check and device moves, its episode bookkeeping, our pass-through wrappers) and the time from the
update's end to the next iteration's first ``act`` (our per-iteration hooks, rsl-rl's logger) are the remainders
``other collection`` and ``logging/other``, so the six parts sum to the iteration. On CUDA every timer synchronises
the device at both ends. The first iteration is dropped (warm-up) and the last has no successor to end it, so
``--iterations 4`` averages two.

Prints one Markdown row per precision, env (``imagination`` or ``simulator``) and N: each part's seconds and % of the
iteration, the iteration's seconds, the share outside the env step, policy inference and the update (rollout storage
+ other collection + logging/other, the overhead the loop adds around the work itself), and env-steps/s of the whole
iteration (N x steps per env / iteration).

    python benchmarks/ppo_iteration.py --world-model runs/wm/ant_adaptive_quick --sizes 1024 4096
    python benchmarks/ppo_iteration.py --config configs/anymal/mopo_medium.yaml \
        --world-model runs/wm/anymal_adaptive_medium --sizes 256 1024 4096 --threads 1
"""

from __future__ import annotations

import argparse
import itertools
import tempfile
from pathlib import Path

import torch
from timing import add_precisions, set_precision

from envs.collection.ppo import rsl_rl_console, runner_config
from envs.sim.make import make_vec_env
from envs.tasks.task import make_task
from mopo.policy.iteration_timing import PARTS, IterationProfiler, IterationSplit, mean_split
from mopo.policy.mopo_config import MopoConfig
from mopo.policy.runner import MopoRunner, RunnerHooks
from mopo.policy.train import train_policy
from worldmodel.base.config import load_config
from worldmodel.base.io import resolve_device, seed_everything
from worldmodel.base.metrics import MetricLogger
from worldmodel.run.checkpoint import load_world_model

ENVS = ("imagination", "simulator")
"""The two loops timed at each N: MOPO-PPO in the world model, and the reference, PPO on the simulator."""
HEADERS = {
    "env_step": "env step",
    "policy_inference": "policy inference",
    "rollout_storage": "rollout storage",
    "other_collection": "other collection",
    "update": "PPO update",
    "logging_other": "logging/other",
}
"""The table's column of each part, ``seconds (% of the iteration)``."""
OUTSIDE = ("rollout_storage", "other_collection", "logging_other")
"""The parts outside the env step, policy inference and rsl-rl's update: what the loop adds around the work."""


def imagination_splits(config: MopoConfig) -> list[IterationSplit]:
    """The split of each complete iteration of one MOPO-PPO run (``config.run_dir`` is written)."""
    profiler = IterationProfiler()
    train_policy(config, profiler=profiler)
    return profiler.splits()


def simulator_splits(config: MopoConfig, task: str, sim_threads: int, folder: Path) -> list[IterationSplit]:
    """The same PPO on ``task``'s vectorized simulator: ``config``'s networks, PPO settings, N
    (``imagination.num_envs``), steps per env, iterations and seed; the runner's rows go to ``folder``."""
    device = resolve_device(config.device)
    if config.torch_threads > 0:
        torch.set_num_threads(config.torch_threads)
    seed_everything(config.seed)
    sim = make_vec_env(make_task(task), config.imagination.num_envs, config.seed, device, sim_threads)
    profiler = IterationProfiler()
    env = profiler.wrap_env(sim)
    with rsl_rl_console(None):
        runner = MopoRunner(env, runner_config(config, algorithm=profiler.algorithm), device=str(device))
    profiler.attach(runner)
    with MetricLogger.to_folder(folder, tensorboard=False) as logger, rsl_rl_console(None):
        hooks = RunnerHooks(logger=logger, eval_interval=config.iterations)
        runner.train(config.iterations, hooks, init_at_random_ep_len=config.init_at_random_ep_len)
    sim.close()
    return profiler.splits()


def row(precision: str, env: str, size: int, steps: int, split: IterationSplit) -> str:
    """The table row of one mean split."""
    shares = split.shares()
    parts = " | ".join(f"{split.seconds[part]:.3f} ({shares[part]:.1f}%)" for part in PARTS)
    outside = sum(shares[part] for part in OUTSIDE)
    rate = size * steps / split.iteration_s
    totals = f"{split.iteration_s:.3f} | {outside:.1f} | {rate:,.0f}"
    return f"| {precision} | {env} | {size} | {steps} | {parts} | {totals} |"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--world-model", required=True, help="a mopo train-wm run folder")
    parser.add_argument("--config", default="configs/ant/mopo.yaml", help="the MOPO-PPO config to time")
    parser.add_argument("--sizes", type=int, nargs="+", default=[1024, 4096], help="numbers of envs N")
    parser.add_argument("--iterations", type=int, default=4, help="PPO iterations per run (>= 3)")
    parser.add_argument("--steps", type=int, default=24, help="num_steps_per_env")
    parser.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    parser.add_argument("--sim-threads", type=int, help="threads of the batched simulator (default: --threads)")
    parser.add_argument("--envs", nargs="+", choices=ENVS, default=list(ENVS), help="the loops to time")
    parser.add_argument("--device", default="cpu")
    add_precisions(parser)
    args = parser.parse_args()
    if args.iterations < 3:
        parser.error(f"--iterations must be >= 3 (the first is warm-up, the last has no end), got {args.iterations}")
    task = load_world_model(args.world_model).meta.task
    print(f"device {args.device}, task {task}, {args.iterations} iterations per run (the first and last not timed)")
    print(
        f"| precision | env | N | steps/env | {' | '.join(f'{HEADERS[part]} [s (%)]' for part in PARTS)} "
        "| iteration [s] | outside step, inference, update [%] | env-steps/s, whole iteration |"
    )
    print("|---" * (len(PARTS) + 7) + "|")
    for size, precision, env in itertools.product(args.sizes, args.precisions, args.envs):
        set_precision(precision)
        with tempfile.TemporaryDirectory() as folder:
            config = load_config(
                MopoConfig,
                args.config,
                [
                    f"world_model={args.world_model}",
                    f"run_dir={Path(folder) / 'run'}",
                    f"imagination.num_envs={size}",
                    f"iterations={args.iterations}",
                    f"num_steps_per_env={args.steps}",
                    "sim_eval_starts=0",
                    "selection_starts=0",
                    f"sim_eval_interval={args.iterations}",
                    f"device={args.device}",
                    f"torch_threads={args.threads}",
                    "tensorboard=false",
                ],
            )
            if env == "imagination":
                splits = imagination_splits(config)
            else:
                splits = simulator_splits(config, task, args.sim_threads or args.threads, Path(folder) / "sim")
        print(row(precision, env, size, args.steps, mean_split(splits[1:])), flush=True)


if __name__ == "__main__":
    main()
