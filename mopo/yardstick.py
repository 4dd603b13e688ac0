"""The behaviour policy as the yardstick of a λ sweep's offline policies, measured as they are.

For every cell (λ, seed) of a sweep (:mod:`mopo.sweep`), :func:`cell_yardstick` sets the cell's final evaluation
beside two measurements of the behaviour that collected the data:

- **the behaviour policy's checkpoint** (:func:`behaviour_checkpoint`: the sweep's ``behaviour_policy``, else the
  collection's ``ppo_final.pt`` beside the dataset folder), evaluated by the cell's own final-evaluation config
  (:func:`mopo.sweep.final_evaluation_config`: the same :class:`~mopo.sim_evaluator.SimEvaluator`, deterministic
  actions, the same held-out starts, horizon and seed, the same world model and imagination with the cell's λ), in
  MuJoCo and in the world model, so the two evaluations differ in the policy only, start by start. A dataset with
  no checkpoint beside it (an imported one) gets no such yardstick, and the record says why
  (``missing``) instead of standing in another number;
- **the data's own continuation** (:func:`mopo.behaviour.behaviour_at_starts`): the recorded rewards over the
  horizon after each start, on the starts where the data holds the whole continuation (the segment runs the
  horizon or ends in a termination; segments cut at their cap are left out, which keeps the early falls, so this
  subset leans low). The offline policy's and the checkpoint's MuJoCo returns are averaged over exactly that
  subset beside it, so the three numbers cover the same starts, whose count is recorded.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from mopo.backend_comparison import json_safe
from mopo.behaviour import behaviour_at_starts
from mopo.evaluate import EvaluateConfig, evaluate_policy
from worldmodel.config import to_dict
from worldmodel.dataset import TrajectoryDataset
from worldmodel.errors import ConfigError

CHECKPOINT_NAME = "ppo_final.pt"
"""The behaviour checkpoint ``mopo collect`` writes beside its ``dataset/`` folder (:mod:`envs.collect`)."""
SIDES = ("imagined_return", "imagined_penalized_return", "simulated_return")
"""The numbers of the checkpoint's evaluation a yardstick records (the names of a sweep cell's record)."""


def behaviour_checkpoint(given: str, dataset: str | Path) -> tuple[Path | None, str]:
    """The behaviour checkpoint a sweep evaluates, and why there is none where there is none.

    Args:
        given: The sweep's ``behaviour_policy`` (empty: look beside the dataset).
        dataset: The dataset folder the cells were evaluated on.

    Returns:
        ``(path, "")``, or ``(None, reason)`` when ``given`` is empty and the dataset's folder holds no
        ``ppo_final.pt`` (a dataset ``mopo collect`` did not make, e.g. an imported one).

    Raises:
        ConfigError: If ``given`` names a file that does not exist.
    """
    if given:
        if not Path(given).is_file():
            raise ConfigError(
                f"sweep: behaviour_policy {given} does not exist; pass a mopo collect's {CHECKPOINT_NAME} (or its "
                "ppo/model_<iteration>.pt), or leave it empty to take the one beside the dataset"
            )
        return Path(given), ""
    path = Path(dataset).parent / CHECKPOINT_NAME
    if path.is_file():
        return path, ""
    return None, (
        f"no behaviour checkpoint: {path} does not exist (a dataset that mopo collect did not make, e.g. an imported "
        "one); pass behaviour_policy=<a collection's ppo_final.pt> to evaluate one"
    )


def evaluate_behaviour(config: EvaluateConfig) -> dict[str, Any]:
    """``mopo evaluate`` of ``config`` (:func:`~mopo.evaluate.evaluate_policy`), or its report read back from
    ``config.out`` when that report was made by the same config (a resumed sweep)."""
    out = Path(config.out)
    if out.is_file():
        report = json.loads(out.read_text())
        if report.get("provenance", {}).get("config") == json.loads(json.dumps(json_safe(to_dict(config)))):
            return {**report, "out": str(out)}
    return evaluate_policy(config)


def cell_yardstick(
    offline: dict[str, Any], behaviour: dict[str, Any] | None, missing: str, dataset: TrajectoryDataset
) -> dict[str, Any]:
    """The yardstick of one cell (module docstring) from two ``mopo evaluate`` reports of one config.

    Args:
        offline: The cell's final evaluation (``final_evaluation.json``).
        behaviour: The checkpoint's evaluation by the same config, or None when there is no checkpoint.
        missing: Why there is none (:func:`behaviour_checkpoint`); ignored with ``behaviour``.
        dataset: The dataset of both evaluations (its recorded rewards give the data's continuation).

    Returns:
        ``behaviour_policy`` (the checkpoint, None without), ``missing`` (None with one), ``iteration`` (its rsl-rl
        iteration), ``evaluation`` (its report's path), the checkpoint's means over the starts for each of
        :data:`SIDES` (None without one), ``starts``, ``horizon``, and ``data``: ``starts``, ``complete_starts``
        and over those complete starts the means ``data_return`` (the data's continuation),
        ``offline_simulated_return`` and ``behaviour_simulated_return`` (MuJoCo), each None when no start is
        complete; ``missing`` there for a dataset without rewards.

    Raises:
        ValueError: If the two reports started from other start rows (they were made by different configs).
    """
    setup = offline["setup"]
    starts = setup["start_rows"]
    record: dict[str, Any] = {
        "behaviour_policy": None,
        "missing": missing or "not evaluated",
        "iteration": None,
        "evaluation": None,
        **dict.fromkeys(SIDES),
        "starts": len(starts),
        "horizon": setup["eval"]["horizon"],
    }
    behaviour_per_start = None
    if behaviour is not None:
        if behaviour["setup"]["start_rows"] != starts:
            raise ValueError(
                f"yardstick: the behaviour evaluation {behaviour.get('out')} started from other rows than the offline "
                f"policy's ({behaviour['setup']['start_rows'][:4]}... vs {starts[:4]}...); both must come from one "
                "final-evaluation config"
            )
        imagined, simulated = behaviour["imagined"], behaviour["simulated"]
        record.update(
            behaviour_policy=behaviour["setup"]["policy"],
            missing=None,
            iteration=(behaviour["setup"].get("policy_metadata") or {}).get("iteration"),
            evaluation=behaviour.get("out"),
            imagined_return=imagined["return_mean"],
            imagined_penalized_return=imagined["penalized_return_mean"],
            simulated_return=simulated["return_mean"],
        )
        behaviour_per_start = behaviour["per_start"]["simulated_return"]
    continuation = behaviour_at_starts(dataset, np.asarray(starts, dtype=np.int64), setup["history"], record["horizon"])
    record["data"] = _on_complete_starts(continuation, offline["per_start"]["simulated_return"], behaviour_per_start)
    return record


def _on_complete_starts(
    continuation: dict[str, Any], offline: list[float | None], behaviour: list[float | None] | None
) -> dict[str, Any]:
    """The data's continuation and the two policies' per-start MuJoCo returns, averaged over the same complete
    starts."""
    if "missing" in continuation:
        return {"starts": len(offline), "complete_starts": 0, "missing": continuation["missing"]}
    complete = np.asarray(continuation["complete"], dtype=bool)

    def mean(values: list[float | None] | None) -> float | None:
        if values is None or not complete.any():
            return None
        array = np.array([math.nan if value is None else value for value in values], dtype=float)[complete]
        return float(array.mean()) if np.isfinite(array).all() else None

    return {
        "starts": int(complete.size),
        "complete_starts": int(complete.sum()),
        "data_return": mean(continuation["returns"]),
        "offline_simulated_return": mean(offline),
        "behaviour_simulated_return": mean(behaviour),
    }
