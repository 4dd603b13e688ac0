"""The pipeline's "Diagnostics: model or optimizer?": the behaviour policy inside the world model, and reward replay.

Two measurements on the pipeline's own collection and world model (:func:`run_diagnostics`):

- **the behaviour policy inside the world model**: the collection's PPO checkpoint evaluated exactly as every sweep
  cell's offline policy, which the sweep already did for its yardstick (:mod:`mopo.yardstick`: by the cell's own
  evaluate config with the checkpoint as the policy, :func:`mopo.sweep.final_evaluation_config`: the same world
  model and imagination with the cell's λ, the same held-out starts, horizon and seed), so each pair differs in the
  policy only; those evaluations are read from the cells' ``yardstick``, not run again;
- **reward replay** (:mod:`mopo.reward_replay`) of the collection's dataset and the world model.

How a pair reads (:func:`reading`, per λ, differences offline − behaviour paired by seed with 95 % t-intervals,
:mod:`mopo.paired_stats`; one seed gives no reading):

- ``optimizer``: the behaviour policy scores measurably higher than the offline policy on the offline policy's own
  objective, the imagined return minus λ·u: a better policy of that objective exists in the model, and PPO did not
  find it;
- ``model``: the world model rates the offline policy not measurably lower than the behaviour policy (imagined
  return) but the simulator rates it measurably lower: model error the penalty did not hold off.

Outputs in ``<pipeline>/diagnostics/``: ``reward_replay.json`` (+ ``.md``) and ``diagnostics.json`` (the pairs,
their readings and the replay's verdict); the behaviour policy's evaluation reports are the sweep's
``behaviour/<cell>.json``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from mopo.backend_comparison import json_safe
from mopo.evaluate import table_number
from mopo.mopo_config import MopoConfig
from mopo.paired_stats import Interval, judge, paired_difference
from mopo.reward_replay import ReplayConfig, replay_rewards, replay_table
from mopo.yardstick import SIDES
from worldmodel.io import atomic_write_json


def run_diagnostics(
    folder: Path,
    dataset: Path,
    world_model: Path,
    cell: MopoConfig,
    cells: list[dict[str, Any]],
    replay_steps: list[int],
) -> dict[str, Any]:
    """Pairs every sweep cell with the behaviour checkpoint's evaluation in its yardstick and replays the rewards;
    writes ``folder``.

    Args:
        folder: Output folder (module docstring).
        dataset: The collection's dataset.
        world_model: The world model the sweep trained in.
        cell: The per-cell MOPO-PPO config of the sweep.
        cells: The sweep's cell records with their ``yardstick`` (:func:`mopo.sweep.run_sweep`'s cells).
        replay_steps: The reward replay's forecast-step bands.

    Returns:
        ``pairs`` (per λ: the behaviour's and the offline policy's means over seeds, ``seeds``, ``reading``; empty
        when the behaviour checkpoint was not evaluated, ``missing`` then says why), ``reward_replay`` (its
        report), ``checkpoint``, ``iteration``, ``num_starts`` and ``horizon``.
    """
    yardsticks = {(r["penalty_lambda"], r["seed"]): r.get("yardstick") or {} for r in cells}
    unmeasured = [y for y in yardsticks.values() if not y.get("behaviour_policy")]
    pairs = [] if unmeasured else [_pair(cells, yardsticks, value) for value in sorted({k[0] for k in yardsticks})]
    first = next(iter(yardsticks.values()), {})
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
        "checkpoint": first.get("behaviour_policy"),
        "iteration": first.get("iteration"),
        "missing": unmeasured[0].get("missing", "not evaluated") if unmeasured else None,
        "num_starts": first.get("starts"),
        "horizon": cell.sim_eval_horizon,
        "pairs": json_safe(pairs),
        "reward_replay": {"out": replay["out"], "data_agrees": replay["data"]["agrees"]},
    }
    atomic_write_json(folder / "diagnostics.json", summary)
    return {**summary, "reward_replay": replay}


def _pair(
    cells: list[dict[str, Any]], yardsticks: dict[tuple[float, int], dict[str, Any]], value: float
) -> dict[str, Any]:
    """The offline policies of λ = ``value`` against the behaviour checkpoint, paired by seed, with the reading."""
    at = [record for record in cells if record["penalty_lambda"] == value]
    behaviour = {r["seed"]: yardsticks[(value, r["seed"])] for r in at}
    differences = {
        key: paired_difference({r["seed"]: r[key] for r in at}, {seed: b[key] for seed, b in behaviour.items()})
        for key in SIDES
    }
    pair = {
        "penalty_lambda": value,
        "seeds": len(at),
        "behaviour": {key: _mean([b[key] for b in behaviour.values()]) for key in SIDES},
        "offline": {key: _mean([r[key] for r in at]) for key in SIDES},
        "offline_minus_behaviour": differences,
    }
    return {**pair, "reading": reading(differences)}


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
    lines = ["## Diagnostics: model or optimizer?", ""]
    if diagnostics["checkpoint"] is None or diagnostics["missing"]:
        lines += [f"The behaviour policy was not evaluated ({diagnostics['missing']}): no pair to read.", ""]
    else:
        iteration = "" if diagnostics["iteration"] is None else f", rsl-rl iteration {diagnostics['iteration']}"
        lines += [
            f"The behaviour policy (`{diagnostics['checkpoint']}`{iteration}) evaluated exactly as each offline "
            f"policy: the same world model and imagination, the same {diagnostics['num_starts']} held-out starts, "
            f"{diagnostics['horizon']} steps and seed (means over seeds; the reading from the differences paired by "
            "seed, 95 % t-intervals).",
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
