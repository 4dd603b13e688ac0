"""The pipeline's "Diagnostics: model or optimizer?": the behaviour policy inside the world model, and reward replay.

Two measurements on the pipeline's own collection and world model, seconds each (:func:`run_diagnostics`):

- **the behaviour policy inside the world model**: the collection's final PPO checkpoint (``collect/ppo_final.pt``,
  :mod:`mopo.behaviour_policy`) evaluated exactly as every sweep cell's offline policy, by the cell's own evaluate
  config with the checkpoint as the policy (:func:`mopo.sweep.final_evaluation_config`: the same world model and
  imagination with the cell's λ, the same held-out starts, horizon and seed), so each pair differs in the policy
  only;
- **reward replay** (:mod:`mopo.reward_replay`) of the collection's dataset and the world model.

How a pair reads (:func:`reading`, per λ, differences offline − behaviour paired by seed with 95 % t-intervals,
:mod:`mopo.paired_stats`; one seed gives no reading):

- ``optimizer``: the behaviour policy scores measurably higher than the offline policy on the offline policy's own
  objective, the imagined return minus λ·u: a better policy of that objective exists in the model, and PPO did not
  find it;
- ``model``: the world model rates the offline policy not measurably lower than the behaviour policy (imagined
  return) but the simulator rates it measurably lower: model error the penalty did not hold off.

Outputs in ``<pipeline>/diagnostics/``: ``behaviour/<cell>.json`` (+ ``.md``, the evaluation reports),
``reward_replay.json`` (+ ``.md``) and ``diagnostics.json`` (the pairs, their readings and the replay's verdict).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from mopo.backend_comparison import json_safe
from mopo.evaluate import evaluate_policy, table_number
from mopo.mopo_config import MopoConfig
from mopo.paired_stats import Interval, judge, paired_difference
from mopo.reward_replay import ReplayConfig, replay_rewards, replay_table
from mopo.sweep import SweepConfig, cell_config, cell_name, final_evaluation_config
from worldmodel.io import atomic_write_json

SIDES = ("imagined_return", "imagined_penalized_return", "simulated_return")
"""The numbers of each policy in a pair (the names of a sweep cell's record)."""


def run_diagnostics(
    folder: Path,
    checkpoint: Path,
    dataset: Path,
    world_model: Path,
    sweep: SweepConfig,
    cell: MopoConfig,
    cells: list[dict[str, Any]],
    replay_steps: list[int],
) -> dict[str, Any]:
    """Evaluates the behaviour checkpoint beside every sweep cell and replays the rewards; writes ``folder``.

    Args:
        folder: Output folder (module docstring).
        checkpoint: The collection's PPO checkpoint.
        dataset: The collection's dataset.
        world_model: The world model the sweep trained in.
        sweep: The sweep's grid.
        cell: The per-cell MOPO-PPO config of the sweep.
        cells: The sweep's cell records (:func:`mopo.sweep.run_cell`).
        replay_steps: The reward replay's forecast-step bands.

    Returns:
        ``pairs`` (per λ: the behaviour's and the offline policy's means over seeds, ``seeds``, ``reading``),
        ``reward_replay`` (its report), ``checkpoint``, ``num_starts`` and ``horizon``.
    """
    behaviour = {}
    for record in cells:
        value, seed = record["penalty_lambda"], record["seed"]
        config = cell_config(cell, sweep, value, seed)
        out = folder / "behaviour" / f"{cell_name(value, seed)}.json"
        report = evaluate_policy(final_evaluation_config(config, sweep, seed, checkpoint, out))
        imagined, simulated = report["imagined"], report["simulated"]
        numbers = (imagined["return_mean"], imagined["penalized_return_mean"], simulated["return_mean"])
        behaviour[(value, seed)] = dict(zip(SIDES, numbers, strict=True))
    pairs = []
    for value in sorted({record["penalty_lambda"] for record in cells}):
        at = [record for record in cells if record["penalty_lambda"] == value]
        differences = {
            key: paired_difference(
                {r["seed"]: r[key] for r in at}, {r["seed"]: behaviour[(value, r["seed"])][key] for r in at}
            )
            for key in SIDES
        }
        pair = {
            "penalty_lambda": value,
            "seeds": len(at),
            "behaviour": {key: _mean([behaviour[(value, r["seed"])][key] for r in at]) for key in SIDES},
            "offline": {key: _mean([r[key] for r in at]) for key in SIDES},
            "offline_minus_behaviour": differences,
        }
        pairs.append({**pair, "reading": reading(differences)})
    replay = replay_rewards(
        ReplayConfig(
            dataset=str(dataset),
            world_model=str(world_model),
            steps=replay_steps,
            seed=cell.seed,
            device=cell.device,
            out=str(folder / "reward_replay.json"),
        )
    )
    summary = {
        "checkpoint": str(checkpoint),
        "num_starts": sweep.final_eval_starts,
        "horizon": cell.sim_eval_horizon,
        "pairs": json_safe(pairs),
        "reward_replay": {"out": replay["out"], "data_agrees": replay["data"]["agrees"]},
    }
    atomic_write_json(folder / "diagnostics.json", summary)
    return {**summary, "reward_replay": replay}


def reading(differences: dict[str, Interval]) -> str:
    """``optimizer``, ``model``, both (``optimizer, model``), ``—`` or ``one seed: no reading`` from the paired
    differences offline − behaviour of each side (module docstring)."""
    verdicts = {key: judge(interval, "higher") for key, interval in differences.items()}
    if any(verdict in ("one seed: no comparison", "no common seed") for verdict in verdicts.values()):
        return "one seed: no reading"
    found = []
    if verdicts["imagined_penalized_return"] == "worse":
        found.append("optimizer")
    if verdicts["imagined_return"] != "worse" and verdicts["simulated_return"] == "worse":
        found.append("model")
    return ", ".join(found) or "—"


def diagnostics_section(diagnostics: dict[str, Any]) -> list[str]:
    """Markdown lines of the pipeline report's section: the pairs, how they read, then the reward replay's tables."""
    lines = [
        "## Diagnostics: model or optimizer?",
        "",
        f"The behaviour policy (`{diagnostics['checkpoint']}`, the collection's final PPO policy) evaluated exactly as "
        f"each offline policy: the same world model and imagination, the same {diagnostics['num_starts']} held-out "
        f"starts, {diagnostics['horizon']} steps and seed (means over seeds; the reading from the differences paired "
        "by seed, 95 % t-intervals).",
        "",
        "| λ | behaviour: imagined | imagined − λ·u | simulated | offline: imagined | imagined − λ·u | simulated "
        "| reading |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for pair in diagnostics["pairs"]:
        cells = [table_number(pair[side][key]) for side in ("behaviour", "offline") for key in SIDES]
        lines.append(f"| {pair['penalty_lambda']:g} | {' | '.join(cells)} | {pair['reading']} |")
    lines += [
        "",
        "*optimizer*: the behaviour policy scores measurably higher on the offline policy's own objective (imagined − "
        "λ·u), so PPO did not find the best policy in the model; *model*: the model rates the offline policy not "
        "measurably lower than the behaviour policy, the simulator measurably lower (model error the penalty did not "
        "hold off).",
        "",
        "### Reward replay",
        "",
        replay_table(diagnostics["reward_replay"]).rstrip(),
        "",
    ]
    return lines


def _mean(values: list[float | None]) -> float | None:
    """The mean, None when a value is missing (non-finite in its report)."""
    return None if any(value is None for value in values) else float(np.mean(values))
