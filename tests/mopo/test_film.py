"""The qualitative film (paper, Appendix B): pose math without rendering, the strip's size, and a real render."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch
from PIL import Image

from envs import make_task
from envs.tasks.anymal_physics import (
    DEFAULT_JOINT_POS,
    quat_to_matrix,
    quaternion_from_roll_pitch,
    roll_pitch_from_gravity,
)
from mopo.reports.film import LABEL_HEIGHT, offscreen_rendering_available, strip_figure
from tests.mopo import test_anymal_imagination as shared

# the session fixtures of the ANYmal imagination tests (a tiny real dataset and a tiny model), shared here
anymal_task = shared.anymal_task
anymal_dataset = shared.anymal_dataset
anymal_windows = shared.anymal_windows
anymal_world_model = shared.anymal_world_model
anymal_checkpoint = shared.anymal_checkpoint


def random_roll_pitch(count: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    return rng.uniform(-3.0, 3.0, count), rng.uniform(-1.5, 1.5, count)


def test_roll_pitch_inverts_the_tasks_projected_gravity(anymal_task) -> None:
    roll, pitch = random_roll_pitch(64)
    qpos = np.zeros((64, anymal_task.model.nq))
    qpos[:, 3:7] = quaternion_from_roll_pitch(roll, pitch)
    qvel = np.zeros((64, anymal_task.model.nv))
    states = anymal_task.physics_states(qpos, qvel, np.zeros((64, anymal_task.model.nsensordata)))
    recovered_roll, recovered_pitch = roll_pitch_from_gravity(states[:, anymal_task.layout.projected_gravity])
    np.testing.assert_allclose(recovered_pitch, pitch, atol=1e-9)
    np.testing.assert_allclose(np.angle(np.exp(1j * (recovered_roll - roll))), 0.0, atol=1e-9)


def test_yaw_and_length_do_not_change_the_recovered_tilt() -> None:
    roll, pitch = random_roll_pitch(16)
    rotation = quat_to_matrix(quaternion_from_roll_pitch(roll, pitch))
    yaw = np.linspace(-3.0, 3.0, 16)
    yawing = np.zeros((16, 3, 3))
    yawing[:, 0, 0], yawing[:, 0, 1], yawing[:, 1, 0], yawing[:, 1, 1] = (
        np.cos(yaw),
        -np.sin(yaw),
        np.sin(yaw),
        np.cos(yaw),
    )
    yawing[:, 2, 2] = 1.0
    gravity = -np.einsum("nji,nj->ni", yawing @ rotation, np.tile([0.0, 0.0, 1.0], (16, 1)))  # R^T (0, 0, -1)
    recovered = roll_pitch_from_gravity(2.5 * gravity)
    np.testing.assert_allclose(recovered[1], pitch, atol=1e-9)
    np.testing.assert_allclose(np.angle(np.exp(1j * (recovered[0] - roll))), 0.0, atol=1e-9)
    level = roll_pitch_from_gravity(np.array([[0.0, 0.0, -1.0]]))
    assert (level[0][0], level[1][0]) == (0.0, 0.0)


def test_pose_puts_joints_at_default_plus_state_and_the_base_at_the_origin(anymal_task) -> None:
    states = np.zeros((2, anymal_task.state_dim))
    states[:, anymal_task.layout.projected_gravity] = [0.0, 0.0, -1.0]
    states[1, anymal_task.layout.joint_pos] = 0.1
    reference = states.copy()
    reference[:, anymal_task.layout.joint_pos] = 0.3  # another pose: another standing height
    qpos = anymal_task.render_pose(states, reference=reference)
    heights = anymal_task.physics_from_states(reference)[0][:, 2]  # set_state's height: the lowest foot touches
    np.testing.assert_allclose(qpos[:, 0:3], np.stack([np.zeros(2), np.zeros(2), heights], axis=1))
    assert not np.allclose(anymal_task.render_pose(states)[:, 2], heights)
    np.testing.assert_allclose(qpos[:, 3:7], [[1.0, 0.0, 0.0, 0.0]] * 2)
    np.testing.assert_allclose(qpos[0, 7:19], DEFAULT_JOINT_POS)
    np.testing.assert_allclose(qpos[1, 7:19], DEFAULT_JOINT_POS + 0.1)


def test_tasks_that_cannot_be_posed_say_so() -> None:
    with pytest.raises(NotImplementedError, match="'ant' cannot be filmed"):
        make_task("ant").render_pose(np.zeros((1, 105)))


def test_strip_has_one_frame_per_horizon_and_a_caption_row() -> None:
    frames = np.zeros((3, 60, 80, 3), dtype=np.uint8)
    figure = strip_figure(frames, ["h = 0", "h = 2", "h = 4"])
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=100)
    assert Image.open(buffer).size == (3 * 80, 60 + LABEL_HEIGHT)


@pytest.fixture(scope="module")
def rendering() -> None:
    available, reason = offscreen_rendering_available()
    if not available:
        pytest.skip(reason)


def test_film_renders_a_strip_of_the_right_size(rendering, anymal_checkpoint, tmp_path) -> None:
    out = tmp_path / "film.png"
    command = [
        sys.executable,
        "-m",
        "mopo.cli.main",
        "film",
        f"world_model={anymal_checkpoint}",
        f"out={out}",
        "horizons=[0,2,4]",
        "history=8",
        "width=64",
        "height=48",
        "video=true",
    ]
    done = subprocess.run(command, capture_output=True, text=True, timeout=120, check=False, env=dict(os.environ))
    assert done.returncode == 0, done.stderr
    assert Image.open(out).size == (3 * 64, 48 + LABEL_HEIGHT)
    summary = json.loads(out.with_suffix(".json").read_text())
    assert summary["horizons"] == [0, 2, 4] and summary["joint_rmse"][0] == 0.0
    assert all(np.isfinite(summary["joint_rmse"]))
    assert out.with_suffix(".gif").is_file()
    pixels = np.asarray(Image.open(out).convert("RGB"), dtype=np.float32)
    assert pixels[:48].std() > 1.0  # something was drawn, not a blank frame
    torch.testing.assert_close(torch.tensor(summary["joint_rmse"][1:]) >= 0, torch.ones(2, dtype=torch.bool))
