"""One MOPO-PPO iteration's time, split into rollout collection (imagination + policy) and the PPO update.

Trains a few rsl-rl PPO iterations in a trained world model at each N and reads the per-iteration times that
rsl-rl measures (``policy/collection_time_s``, ``policy/update_time_s`` in the run's ``metrics.jsonl``); the
first iteration is dropped (warm-up). Prints Markdown rows: imagined env-steps/s of the rollout collection and of
the whole iteration (collection + update), the rate a policy's imagined budget is bought at.

    python benchmarks/ppo_iteration.py --world-model runs/wm/ant_adaptive_quick --sizes 1024 4096
    python benchmarks/ppo_iteration.py --config configs/anymal/mopo_medium.yaml \
        --world-model runs/wm/anymal_adaptive_medium --sizes 256 1024 4096 --threads 1
"""

from __future__ import annotations

import argparse
import itertools
import tempfile
from pathlib import Path

import numpy as np
from timing import add_precisions, set_precision

from mopo.policy.mopo_config import MopoConfig
from mopo.policy.train import train_policy
from worldmodel.base.config import load_config
from worldmodel.base.metrics import read_jsonl


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--world-model", required=True, help="a mopo train-wm run folder")
    parser.add_argument("--config", default="configs/ant/mopo.yaml", help="the MOPO-PPO config to time")
    parser.add_argument("--sizes", type=int, nargs="+", default=[1024, 4096], help="numbers of imagined envs N")
    parser.add_argument("--iterations", type=int, default=4)
    parser.add_argument("--steps", type=int, default=24, help="num_steps_per_env")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--device", default="cpu")
    add_precisions(parser)
    args = parser.parse_args()
    print(f"device {args.device}")
    print(
        "| precision | N | steps/env | collection [s] | update [s] | iteration [s] "
        "| imagined env-steps/s in collection | imagined env-steps/s, whole iteration |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for size, precision in itertools.product(args.sizes, args.precisions):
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
                    f"sim_eval_interval={args.iterations}",
                    f"device={args.device}",
                    f"torch_threads={args.threads}",
                    "tensorboard=false",
                ],
            )
            train_policy(config)
            rows = [r for r in read_jsonl(Path(folder) / "run" / "metrics.jsonl") if "policy/collection_time_s" in r]
        collection = np.mean([r["policy/collection_time_s"] for r in rows[1:]])
        update = np.mean([r["policy/update_time_s"] for r in rows[1:]])
        print(
            f"| {precision} | {size} | {args.steps} | {collection:.2f} | {update:.2f} | {collection + update:.2f} | "
            f"{size * args.steps / collection:,.0f} | {size * args.steps / (collection + update):,.0f} |"
        )


if __name__ == "__main__":
    main()
