"""Offline checkpoint selection: the best offline candidate is exported, the simulator's results never choose it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from mopo.evaluation.sim_evaluator import SimEvalConfig
from mopo.imagination.config import ImaginationConfig
from mopo.imagination.data import load_imagination_data
from mopo.policy.mopo_config import MopoConfig
from mopo.policy.policy_file import load_policy
from mopo.policy.selection import CRITERION, CandidateScorer, choose, hindsight, read_candidates, select
from mopo.policy.train import train_policy
from tests.mopo.test_train import TINY_WM, tiny_overrides
from worldmodel.base.config import load_config
from worldmodel.base.metrics import read_jsonl
from worldmodel.run.checkpoint import load_world_model
from worldmodel.run.train_config import TrainConfig
from worldmodel.training.trainer import Trainer


@pytest.fixture(scope="module")
def wm_run(ant_dataset, tmp_path_factory: pytest.TempPathFactory) -> Path:
    run_dir = tmp_path_factory.mktemp("selection_wm")
    Trainer(load_config(TrainConfig, None, [f"data.path={ant_dataset.path}", f"run_dir={run_dir}", *TINY_WM])).fit()
    return run_dir


@pytest.fixture(scope="module")
def run(wm_run: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    """Three PPO iterations with a candidate (and a simulator evaluation) after each."""
    run_dir = tmp_path_factory.mktemp("selection_policy") / "run"
    overrides = tiny_overrides(wm_run, run_dir, "sim_eval_interval=1", "selection_starts=4")
    return run_dir, train_policy(load_config(MopoConfig, None, overrides))


def candidate(iteration: int, score: float) -> dict:
    return {"iteration": iteration, "score": {"penalized_return": score}}


def test_choose_takes_the_best_offline_criterion() -> None:
    choice = choose([candidate(1, 3.0), candidate(2, 7.5), candidate(3, -1.0)])
    assert choice["criterion"] == CRITERION
    assert choice["selected_iteration"] == 2 and choice["selected_offline_return"] == 7.5
    assert choose([candidate(1, 2.0), candidate(2, 2.0)])["selected_iteration"] == 2  # a tie goes to the later
    assert choose([candidate(1, float("nan")), candidate(2, -5.0)])["selected_iteration"] == 2  # NaN never wins
    assert choose([]) is None


def test_regret_against_the_best_candidate_in_hindsight(tmp_path: Path) -> None:
    for iteration, value in ((1, 4.0), (2, 10.0), (3, 6.5)):
        path = tmp_path / "sim_eval" / f"iteration_{iteration:06d}.json"
        path.parent.mkdir(exist_ok=True)
        path.write_text(json.dumps({"simulated": {"return_mean": value}}))
    choice = choose([candidate(1, 9.0), candidate(2, 1.0), candidate(3, 2.0)])
    record = hindsight(tmp_path, choice)
    assert record["selected_iteration"] == 1 and record["selected_sim_return"] == 4.0
    assert record["hindsight_iteration"] == 2 and record["hindsight_sim_return"] == 10.0
    assert record["regret"] == 6.0
    (tmp_path / "sim_eval" / "iteration_000001.json").unlink()
    assert hindsight(tmp_path, choice)["regret"] is None  # the selected candidate was never simulated


def test_run_exports_the_offline_choice(run) -> None:
    run_dir, summary = run
    candidates = read_candidates(run_dir)
    assert [c["iteration"] for c in candidates] == [1, 2, 3]
    rows = {row["step"]: row for row in read_jsonl(run_dir / "metrics.jsonl") if "selection/offline_return" in row}
    for entry in candidates:  # the logged offline score is the one the choice reads
        assert rows[entry["iteration"]]["selection/offline_penalized_return"] == pytest.approx(
            entry["score"]["penalized_return"], rel=1e-6
        )
    best = max(candidates, key=lambda c: (c["score"]["penalized_return"], c["iteration"]))
    selection = summary["selection"]
    assert selection["selected_iteration"] == best["iteration"]
    assert json.loads((run_dir / "selection.json").read_text())["selected_iteration"] == best["iteration"]
    sims = [c["sim_return"] for c in selection["candidates"]]
    assert selection["hindsight_sim_return"] == max(sims) and selection["regret"] >= 0.0
    policy, metadata = load_policy(run_dir)
    assert metadata["selected_iteration"] == best["iteration"] and metadata["iterations"] == 3
    exported = [t for t in policy.state_dict().values() if t.dim() == 2]

    def exported_weights(entry: dict) -> bool:
        weights = [t for t in entry["actor_state_dict"].values() if t.dim() == 2]
        return bool(exported) and all(any(torch.equal(w, e) for e in exported) for w in weights)

    assert exported_weights(best)  # the chosen candidate's weights, not another iteration's
    assert not any(exported_weights(entry) for entry in candidates if entry is not best)


def test_selection_ignores_the_simulator_results(run) -> None:
    run_dir, summary = run
    chosen = summary["selection"]["selected_iteration"]
    others = [it for it in (1, 2, 3) if it != chosen]
    for path in (run_dir / "sim_eval").glob("iteration_*.json"):  # poison: a non-chosen candidate is best in sim
        report = json.loads(path.read_text())
        report["simulated"]["return_mean"] = 1e9 if path.stem.endswith(f"{others[0]:06d}") else -1e9
        path.write_text(json.dumps(report))
    poisoned = select(run_dir).record
    assert poisoned["selected_iteration"] == chosen
    assert poisoned["hindsight_iteration"] == others[0] and poisoned["regret"] == pytest.approx(2e9)
    for path in (run_dir / "sim_eval").glob("iteration_*.json"):
        path.unlink()
    assert select(run_dir).record["selected_iteration"] == chosen


def test_scorer_starts_come_from_the_training_split(wm_run: Path, task) -> None:
    world_model = load_world_model(wm_run, "cpu")
    data = load_imagination_data(world_model, torch.device("cpu"))
    imagination = ImaginationConfig(history=16, num_envs=4, device="cpu")
    scorer = CandidateScorer(SimEvalConfig(4, 6, "train", 0), imagination, world_model, data, task)
    rows = scorer.evaluator.histories.index.cpu().numpy()
    segments = np.searchsorted(data.dataset.segment_starts, rows, side="right") - 1
    assert set(segments.tolist()) <= set(np.asarray(data.train.segment_ids).tolist())
    score = scorer.score(lambda obs: torch.zeros(obs.shape[0], task.action_dim))
    assert score["return"] >= score["penalized_return"]  # the penalty λ·u/u_ref is >= 0
    assert 1.0 <= score["episode_length"] <= 6.0 and np.isfinite(score["uncertainty_mean"])
    scorer.close()
