"""A sweep cell's yardstick on hand-made reports: the checkpoint's numbers, and the data's continuation with both
policies averaged over exactly the starts where it is complete."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from mopo.yardstick import cell_yardstick
from tests.worldmodel.test_dataset import make_meta, make_segment
from worldmodel.dataset import TrajectoryDataset
from worldmodel.dataset_format import EndReason
from worldmodel.dataset_writer import DatasetWriter


@pytest.fixture
def dataset(tmp_path: Path) -> TrajectoryDataset:
    """A segment cut at its cap after 8 rows (rewards 0..7), then one terminated after 4 (rewards 10, 20, 30, 0)."""
    meta = dataclasses.replace(make_meta(has_termination=True), has_rewards=True, has_end_reasons=True)
    with DatasetWriter(tmp_path / "d", meta) as writer:
        writer.append_segment(**make_segment(8, 1, meta), rewards=np.arange(8.0), end_reason=EndReason.SEGMENT_CAP)
        terminated = make_segment(4, 0, meta)
        writer.append_segment(**terminated, rewards=[10.0, 20.0, 30.0, 0.0], end_reason=EndReason.TERMINATED)
    return TrajectoryDataset.open(tmp_path / "d")


def report(start_rows: list[int], simulated: list[float], imagined: float = 0.0, policy: str = "run") -> dict:
    """The parts of a ``mopo evaluate`` report a yardstick reads: history 2, horizon 3."""
    return {
        "setup": {
            "start_rows": start_rows,
            "history": 2,
            "eval": {"horizon": 3},
            "policy": policy,
            "policy_metadata": {"kind": "behaviour_policy", "iteration": 7},
        },
        "imagined": {"return_mean": imagined, "penalized_return_mean": imagined - 1.0},
        "simulated": {"return_mean": float(np.mean(simulated))},
        "per_start": {"simulated_return": simulated},
        "out": f"{policy}.json",
    }


def test_both_policies_are_averaged_over_the_starts_whose_continuation_is_complete(dataset) -> None:
    # Start rows 0, 5, 8: continuations 1 + 2 + 3 = 6 (complete), 6 then the cap (incomplete), 20 + 30 and the
    # termination (complete); test_evaluate.py::test_behaviour_return_from_the_starts computes them by hand.
    offline = report([0, 5, 8], [1.0, 100.0, 3.0])
    behaviour = report([0, 5, 8], [2.0, -100.0, 6.0], imagined=5.0, policy="ppo_final.pt")
    record = cell_yardstick(offline, behaviour, "", dataset)
    assert record["behaviour_policy"] == "ppo_final.pt" and record["missing"] is None and record["iteration"] == 7
    assert record["simulated_return"] == pytest.approx(-92.0 / 3)  # over every start, as the offline policy's
    assert record["imagined_return"] == 5.0 and record["imagined_penalized_return"] == 4.0
    assert record["evaluation"] == "ppo_final.pt.json" and record["starts"] == 3 and record["horizon"] == 3
    assert record["data"] == {
        "starts": 3,
        "complete_starts": 2,
        "data_return": pytest.approx(28.0),  # (6 + 50) / 2
        "offline_simulated_return": pytest.approx(2.0),  # (1 + 3) / 2: the start cut at the cap is left out
        "behaviour_simulated_return": pytest.approx(4.0),  # (2 + 6) / 2
    }


def test_without_a_checkpoint_the_record_says_why_and_keeps_the_data(dataset) -> None:
    record = cell_yardstick(report([0, 5, 8], [1.0, 100.0, 3.0]), None, "no behaviour checkpoint: x", dataset)
    assert record["behaviour_policy"] is None and record["missing"] == "no behaviour checkpoint: x"
    assert record["simulated_return"] is None and record["imagined_return"] is None
    assert record["data"]["offline_simulated_return"] == pytest.approx(2.0)
    assert record["data"]["behaviour_simulated_return"] is None
    # only the cap-cut start: no complete start, so no number stands for the subset
    record = cell_yardstick(report([5], [1.0]), None, "none", dataset)
    assert record["data"]["complete_starts"] == 0 and record["data"]["data_return"] is None


def test_reports_from_other_starts_are_refused(dataset) -> None:
    with pytest.raises(ValueError, match="other rows"):
        cell_yardstick(report([0, 5], [1.0, 2.0]), report([0, 8], [1.0, 2.0]), "", dataset)
