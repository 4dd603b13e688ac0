"""Tasks as plug-ins: a task in a separate package, declared only by its entry point, is found and collects data.

The plug-in is a tiny distribution written into a temporary folder: ``<name>.py`` and
``<name>-0.1.dist-info/{METADATA, entry_points.txt}``; importlib.metadata finds it once the folder is on the path
(as pip would have installed it). Nothing of this repository is edited or registered by hand.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from envs.sim.make import make_vec_env
from envs.tasks.task import ENTRY_POINT_GROUP, TaskPluginError, describe_tasks, make_task, task_names
from worldmodel.data.dataset import TrajectoryDataset

PENDULUM = '''
from __future__ import annotations

import gymnasium
import numpy as np
import torch

from envs.tasks.task import StateLayout, Task


class PendulumTask(Task):
    """gymnasium's InvertedPendulum-v5: state = observation (cart, angle, their velocities); +1 while upright."""

    name = "pendulum_plugin"
    layout = StateLayout.from_sizes({"cart_pos": 1, "pole_angle": 1, "cart_vel": 1, "pole_vel": 1})
    state_dim = 4
    action_dim = 1
    has_termination = True
    episode_length = 1000
    dt = 0.04

    def make_env(self, seed=None):
        env = gymnasium.make("InvertedPendulum-v5", max_episode_steps=self.episode_length)
        if seed is not None:
            env.reset(seed=seed)
        return env

    def reward(self, state, action, next_state, **extra):
        alive = (~self.terminated(next_state)).to(next_state.dtype)
        return alive, {"alive": alive}

    def terminated(self, next_state, **extra):
        angle = next_state[:, self.layout.pole_angle][:, 0]
        return ~torch.isfinite(next_state).all(dim=-1) | (angle.abs() > 0.2)

    def policy_observation(self, state, **extra):
        return state

    def set_state(self, env, state):
        state = np.asarray(state, dtype=np.float64)
        env.unwrapped.set_state(state[:2], state[2:])

    def state_from_env(self, env, obs):
        return np.array(obs, dtype=np.float64)
'''


def write_plugin(folder: Path, distribution: str, module: str, source: str, entry_points: dict[str, str]) -> Path:
    """Writes a one-module distribution ``distribution`` declaring ``entry_points`` (name -> "module:Class")."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"{module}.py").write_text(source)
    info = folder / f"{distribution}-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {distribution}\nVersion: 0.1\n")
    lines = "".join(f"{name} = {value}\n" for name, value in entry_points.items())
    (info / "entry_points.txt").write_text(f"[{ENTRY_POINT_GROUP}]\n{lines}")
    return folder


@pytest.fixture
def pendulum_plugin(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """The pendulum plug-in's folder, on sys.path for this test."""
    folder = write_plugin(
        tmp_path / "plugin",
        "mopo_wm_test_pendulum",
        "mopo_wm_test_pendulum",
        PENDULUM,
        {"pendulum_plugin": "mopo_wm_test_pendulum:PendulumTask"},
    )
    monkeypatch.syspath_prepend(str(folder))
    return folder


def test_a_plugin_task_is_listed_described_and_made(pendulum_plugin: Path) -> None:
    assert "pendulum_plugin" in task_names()
    row = next(row for row in describe_tasks() if row["name"] == "pendulum_plugin")
    assert row == {
        "name": "pendulum_plugin",
        "class_path": "mopo_wm_test_pendulum:PendulumTask",
        "state_dim": 4,
        "action_dim": 1,
        "source": "entry point",
    }
    task = make_task("pendulum_plugin")
    env = make_vec_env(task, 2, seed=0)
    _, rewards, _, extras = env.step(torch.zeros(2, 1))
    assert extras["transition"].next_states.shape == (2, 4) and rewards.tolist() == [1.0, 1.0]


def test_a_broken_plugin_fails_in_one_line_naming_its_entry_point(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    broken = "raise ImportError('needs the pendulum SDK')\n"
    folder = write_plugin(
        tmp_path / "broken",
        "mopo_wm_test_broken",
        "mopo_wm_test_broken",
        broken,
        {"broken_plugin": "mopo_wm_test_broken:X"},
    )
    monkeypatch.syspath_prepend(str(folder))
    assert "broken_plugin" in task_names()  # listing names imports no task module (built-in ones neither)
    assert "mopo_wm_test_broken" not in sys.modules
    with pytest.raises(TaskPluginError) as caught:
        make_task("broken_plugin")
    message = str(caught.value)
    assert "\n" not in message
    assert "'broken_plugin' = 'mopo_wm_test_broken:X'" in message and "ImportError: needs the pendulum SDK" in message
    assert isinstance(caught.value, ValueError)  # the CLI reports ValueErrors as one line (mopo/cli/main.py, main)


def test_a_plugin_entry_point_must_name_a_task_of_that_name(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    source = PENDULUM + "\nclass NotATask:\n    name = 'plain'\n"
    entry_points = {"plain": "mopo_wm_test_mixed:NotATask", "renamed": "mopo_wm_test_mixed:PendulumTask"}
    folder = write_plugin(tmp_path / "mixed", "mopo_wm_test_mixed", "mopo_wm_test_mixed", source, entry_points)
    monkeypatch.syspath_prepend(str(folder))
    with pytest.raises(TaskPluginError, match=r"must name a subclass of envs\.tasks\.task\.Task"):
        make_task("plain")
    with pytest.raises(TaskPluginError, match="name attribute is 'pendulum_plugin'; set name = 'renamed'"):
        make_task("renamed")


@pytest.mark.slow
def test_the_cli_collects_a_plugin_task_with_no_edit_of_ours(pendulum_plugin: Path, tmp_path: Path) -> None:
    out = tmp_path / "collect"
    config = tmp_path / "collect.yaml"
    config.write_text(
        f"task: pendulum_plugin\nnum_envs: 2\niterations: 1\nnum_steps_per_env: 8\ntensorboard: false\nout_dir: {out}\n"
    )
    environment = {**os.environ, "OMP_NUM_THREADS": "1"}
    environment["PYTHONPATH"] = os.pathsep.join([str(pendulum_plugin), *filter(None, [os.environ.get("PYTHONPATH")])])
    result = subprocess.run(
        [sys.executable, "-m", "mopo.cli.main", "collect", "--config", str(config)],
        capture_output=True,
        text=True,
        env=environment,
        timeout=120,
        check=False,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    summary = json.loads(result.stdout[result.stdout.index("{") :])
    assert summary["transitions"] == 16
    dataset = TrajectoryDataset.open(out / "dataset")
    assert dataset.meta.task == "pendulum_plugin" and dataset.meta.state_dim == 4 and dataset.num_transitions == 16


def test_two_plugins_declaring_one_name_are_refused(
    pendulum_plugin: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    entry_points = {"pendulum_plugin": "mopo_wm_test_other:PendulumTask"}
    folder = write_plugin(tmp_path / "other", "mopo_wm_test_other", "mopo_wm_test_other", PENDULUM, entry_points)
    monkeypatch.syspath_prepend(str(folder))
    with pytest.raises(TaskPluginError, match=r"'pendulum_plugin' .* is declared twice"):
        task_names()
