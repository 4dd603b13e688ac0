"""The episode-end figure's numbers, from metrics rows written as a MOPO-PPO run writes them."""

from __future__ import annotations

import json

import numpy as np

from mopo.imagination.episodes import END_CAUSES
from mopo.reports.episode_figures import episode_curves, plot_episode_curves


def write_run(folder, lengths, guard_counts, horizon_counts) -> None:
    folder.mkdir(parents=True)
    rows = [{"step": 0, "sim/return": 0.0}]  # an evaluation row without episode metrics is skipped
    for step, (length, guard, horizon) in enumerate(zip(lengths, guard_counts, horizon_counts, strict=True), 1):
        row = {"step": step, "imagination/episode_length": length}
        row.update({f"imagination/{cause}": 0.0 for cause in END_CAUSES})
        row["imagination/out_of_range_terminations"] = guard
        row["imagination/horizon_time_outs"] = horizon
        rows.append(row)
    (folder / "metrics.jsonl").write_text("".join(json.dumps(row) + "\n" for row in rows))


def test_lengths_and_shares_over_env_steps(tmp_path) -> None:
    write_run(tmp_path / "a", [50.0, 10.0, 3.0], [1.0, 30.0, 90.0], [3.0, 10.0, 10.0])
    write_run(tmp_path / "b", [60.0, 20.0], [0.0, 10.0], [4.0, 10.0])
    curves = episode_curves([("0", tmp_path / "a"), ("0", tmp_path / "b")], {"0": 1024})
    curve = curves["0"]
    np.testing.assert_array_equal(curve["env_steps"], [1024, 2048])  # the iterations both seeds have
    np.testing.assert_array_equal(curve["episode_length"], [[50.0, 10.0], [60.0, 20.0]])
    np.testing.assert_allclose(curve["share/out_of_range_terminations"], [[0.25, 0.75], [0.0, 0.5]])
    total = sum(np.nan_to_num(curve[f"share/{cause}"]) for cause in END_CAUSES)
    np.testing.assert_allclose(total, 1.0)
    path = plot_episode_curves(curves, tmp_path / "episodes.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_runs_without_episode_rows_give_no_curve(tmp_path) -> None:
    (tmp_path / "empty").mkdir()
    assert episode_curves([("0", tmp_path / "empty"), ("0", tmp_path / "missing")], {"0": 1}) == {}
