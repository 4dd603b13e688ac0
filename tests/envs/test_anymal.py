"""ANYmal-D: the MJCF against the URDF, standing, state extraction, PD torques, contacts, rewards, collection."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np
import pytest
import torch

from envs import make_task
from envs.collection.collect import CollectConfig, collect
from envs.sim.batched_sim import BatchedSim
from envs.sim.make import make_env, make_vec_env
from envs.tasks.anymal import REWARD_WEIGHTS, AnymalContext, AnymalTask
from envs.tasks.anymal_physics import CONTACT_NAMES, DEFAULT_JOINT_POS, JOINT_NAMES
from worldmodel.base.config import load_config
from worldmodel.data.dataset import TrajectoryDataset

ROOT = Path(__file__).resolve().parents[2]
URDF = Path(__file__).parent / "robots" / "anymal_d" / "anymal.urdf"  # ANYbotics' URDF, vendored with its BSD licence


@pytest.fixture(scope="module")
def task() -> AnymalTask:
    return make_task("anymal")  # type: ignore[return-value]  # registered as AnymalTask


# ----------------------------------------------------------------------------------------------------------
# The model against the URDF
# ----------------------------------------------------------------------------------------------------------


def _origin(element: ET.Element | None) -> tuple[np.ndarray, np.ndarray]:
    node = element.find("origin") if element is not None else None
    xyz = np.array([float(v) for v in (node.get("xyz", "0 0 0") if node is not None else "0 0 0").split()])
    r, p, y = (float(v) for v in (node.get("rpy", "0 0 0") if node is not None else "0 0 0").split())
    rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    return xyz, rz @ ry @ rx


def urdf_bodies() -> dict[str, dict]:
    """The URDF lumped as the MJCF promises: one body per moving part (+ welded FOOT), composite inertials."""
    root = ET.parse(URDF).getroot()
    links = {link.get("name"): link for link in root.findall("link")}
    children: dict[str, list[ET.Element]] = {}
    for joint in root.findall("joint"):
        children.setdefault(joint.find("parent").get("link"), []).append(joint)
    bodies: dict[str, dict] = {"base": {"parts": [], "pos": np.zeros(3), "rot": np.eye(3), "joint": None}}

    def walk(link: str, body: str, pos: np.ndarray, rot: np.ndarray) -> None:
        bodies[body]["parts"].append((link, pos, rot))
        for joint in children.get(link, []):
            child = joint.find("child").get("link")
            xyz, rj = _origin(joint)
            p, r = pos + rot @ xyz, rot @ rj
            if joint.get("name") in JOINT_NAMES or child.endswith("_FOOT"):
                bodies[child] = {"parts": [], "pos": p, "rot": r, "joint": joint}
                walk(child, child, np.zeros(3), np.eye(3))
            else:
                walk(child, body, p, r)

    walk("base", "base", np.zeros(3), np.eye(3))
    for body in bodies.values():
        masses, centres, inertias = [], [], []
        for link, pos, rot in body["parts"]:
            inertial = links[link].find("inertial")
            if inertial is None:
                continue
            xyz, ri = _origin(inertial)
            a = {k: float(v) for k, v in inertial.find("inertia").attrib.items()}
            tensor = np.array(
                [[a["ixx"], a["ixy"], a["ixz"]], [a["ixy"], a["iyy"], a["iyz"]], [a["ixz"], a["iyz"], a["izz"]]]
            )
            masses.append(float(inertial.find("mass").get("value")))
            centres.append(pos + rot @ xyz)
            inertias.append((rot @ ri) @ tensor @ (rot @ ri).T)
        mass = sum(masses)
        com = sum(m * c for m, c in zip(masses, centres, strict=True)) / mass
        total = sum(
            i + m * ((c - com) @ (c - com) * np.eye(3) - np.outer(c - com, c - com))
            for m, c, i in zip(masses, centres, inertias, strict=True)
        )
        body.update(mass=mass, com=com, inertia=total)
    return bodies


def test_mjcf_matches_the_urdf(task: AnymalTask) -> None:
    model = task.model
    bodies = urdf_bodies()
    assert model.nq == 19 and model.nv == 18 and model.nu == 12
    assert model.nmesh == 0 and model.njnt == 13 and model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    assert set(bodies) == {model.body(i).name for i in range(1, model.nbody)}
    assert abs(sum(b["mass"] for b in bodies.values()) - model.body_mass.sum()) < 1e-4
    for name, body in bodies.items():
        b = model.body(name)
        assert abs(b.mass[0] - body["mass"]) < 1e-4, name
        np.testing.assert_allclose(b.ipos, body["com"], atol=1e-5, err_msg=name)
        frame = np.zeros(9)
        mujoco.mju_quat2Mat(frame, b.iquat)
        frame = frame.reshape(3, 3)
        np.testing.assert_allclose(frame @ np.diag(b.inertia) @ frame.T, body["inertia"], atol=1e-6, err_msg=name)
        if name != "base":
            np.testing.assert_allclose(b.pos, body["pos"], atol=1e-6, err_msg=name)
            rot = np.zeros(9)
            mujoco.mju_quat2Mat(rot, b.quat)
            np.testing.assert_allclose(rot.reshape(3, 3), body["rot"], atol=1e-6, err_msg=name)
        joint = body["joint"]
        if joint is not None and joint.get("type") == "revolute":
            j = model.joint(joint.get("name"))
            limit = joint.find("limit")
            np.testing.assert_allclose(j.axis, [float(v) for v in joint.find("axis").get("xyz").split()])
            np.testing.assert_allclose(j.range, [float(limit.get("lower")), float(limit.get("upper"))], atol=1e-6)
            actuator = model.actuator(joint.get("name"))
            np.testing.assert_allclose(actuator.forcerange, [-float(limit.get("effort")), float(limit.get("effort"))])
    assert model.opt.timestep == 0.005 and model.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL
    assert "ANYbotics" in (ROOT / "envs" / "tasks" / "assets" / "anymal_d.xml").read_text()[:3000]


# ----------------------------------------------------------------------------------------------------------
# Standing, state extraction, torques
# ----------------------------------------------------------------------------------------------------------


def level_state(task: AnymalTask) -> np.ndarray:
    """The default pose at rest, level: (1, 45)."""
    state = np.zeros((1, task.state_dim))
    state[0, task.layout.projected_gravity] = [0.0, 0.0, -1.0]
    return state


def test_zero_actions_for_five_seconds_keep_the_robot_standing_on_its_feet(task: AnymalTask) -> None:
    env = make_env(task, seed=0)
    task.set_state(env, level_state(task)[0])
    for _ in range(250):
        state, _, terminated, _, info = env.step(np.zeros(12))
        assert not terminated
    layout = task.layout
    assert state[layout.projected_gravity][2] < -0.995  # within ~5 degrees of level
    height = env.unwrapped.sim.qpos[0, 2]
    assert 0.45 < height < 0.65, height
    np.testing.assert_array_equal(info["contacts"], [0, 0, 0, 0, 1, 1, 1, 1])
    assert np.abs(state[layout.joint_pos]).max() < 0.15 and np.abs(state[layout.base_lin_vel]).max() < 0.05


def test_state_is_in_the_base_frame(task: AnymalTask) -> None:
    qpos = np.zeros((2, 19))
    qvel = np.zeros((2, 18))
    qpos[:, 7:] = DEFAULT_JOINT_POS
    qpos[0, 3] = 1.0  # level
    qpos[1, 3:7] = [np.cos(np.pi / 4), np.sin(np.pi / 4), 0, 0]  # rolled +90 degrees about x
    qvel[:, 0:3] = [1.0, 2.0, 3.0]  # world frame
    qvel[:, 3:6] = [0.1, 0.2, 0.3]  # MuJoCo's free joint: already in the body frame
    states = task.physics_states(qpos, qvel, np.zeros((2, task.model.nsensordata)))
    layout = task.layout
    np.testing.assert_allclose(states[0, layout.projected_gravity], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(states[1, layout.projected_gravity], [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(states[0, layout.base_lin_vel], [1, 2, 3], atol=1e-12)
    np.testing.assert_allclose(states[1, layout.base_lin_vel], [1, 3, -2], atol=1e-12)  # R^T v for Rx(90)
    np.testing.assert_allclose(states[:, layout.base_ang_vel], [[0.1, 0.2, 0.3]] * 2)
    np.testing.assert_allclose(states[:, layout.joint_pos], 0.0, atol=1e-12)
    qpos_back, qvel_back = task.physics_from_states(states)  # set_state's inverse (yaw 0, height from the feet)
    again = task.physics_states(qpos_back, qvel_back, np.zeros((2, task.model.nsensordata)))
    np.testing.assert_allclose(again, states, atol=1e-9)


def test_state_torques_are_the_pd_law_of_the_last_physics_step(task: AnymalTask) -> None:
    rng = np.random.default_rng(0)
    qpos, qvel = task.physics_reset(rng, 1)
    action = rng.uniform(-1, 1, (1, 12))
    sim = BatchedSim(task.model, 1, task.decimation)
    sim.set(np.zeros(1, dtype=int), qpos, qvel)
    sim.step(task.physics_control(action))
    state = task.physics_states(sim.qpos, sim.qvel, sim.sensordata)[0]

    data = mujoco.MjData(task.model)  # the same three physics steps by hand, then the PD law of the fourth
    data.qpos[:], data.qvel[:], data.ctrl[:] = qpos[0], qvel[0], task.physics_control(action)[0]
    for _ in range(task.decimation - 1):
        mujoco.mj_step(task.model, data)
    target = DEFAULT_JOINT_POS + 0.5 * action[0]
    pd = np.clip(300.0 * (target - data.qpos[7:]) - 6.0 * data.qvel[6:], -80.0, 80.0)
    np.testing.assert_allclose(state[task.layout.joint_torque], pd, atol=1e-6)
    assert np.abs(pd).max() > 10.0  # not a trivial comparison


def test_batched_sim_matches_a_python_loop_over_mjdata(task: AnymalTask) -> None:
    rng = np.random.default_rng(1)
    qpos, qvel = task.physics_reset(rng, 3)
    ctrl = task.physics_control(rng.uniform(-1, 1, (3, 12)))
    sim = BatchedSim(task.model, 3, task.decimation, num_threads=2)
    sim.set(np.arange(3), qpos, qvel)
    sim.step(ctrl)
    for i in range(3):
        data = mujoco.MjData(task.model)
        data.qpos[:], data.qvel[:], data.ctrl[:] = qpos[i], qvel[i], ctrl[i]
        for _ in range(task.decimation):
            mujoco.mj_step(task.model, data)
        np.testing.assert_allclose(sim.qpos[i], data.qpos, atol=1e-9)
        np.testing.assert_allclose(sim.qvel[i], data.qvel, atol=1e-7)
    sim.close()


# ----------------------------------------------------------------------------------------------------------
# Contacts and termination on scripted poses
# ----------------------------------------------------------------------------------------------------------


def scripted(task: AnymalTask, quat: list[float], joints: list[float], height: float) -> tuple[np.ndarray, bool]:
    sim = BatchedSim(task.model, 1, task.decimation)
    qpos = np.zeros((1, 19))
    qpos[0, 2], qpos[0, 3:7], qpos[0, 7:] = height, quat, joints
    sim.set(np.zeros(1, dtype=int), qpos, np.zeros((1, 18)))
    sim.forward(np.zeros(1, dtype=int), np.array([joints]))
    return task.physics_contacts(sim.sensordata)[0], bool(task.physics_base_contact(sim.sensordata)[0])


def test_contact_and_termination_flags_on_scripted_poses(task: AnymalTask) -> None:
    standing_height = task.physics_from_states(level_state(task))[0][0, 2]
    contacts, base = scripted(task, [1, 0, 0, 0], list(DEFAULT_JOINT_POS), standing_height - 0.002)
    np.testing.assert_array_equal(contacts, [0, 0, 0, 0, 1, 1, 1, 1])
    assert not base
    kneeling = [0, 0, -2.4, 0, 0, -2.4, 0, 0, 2.4, 0, 0, 2.4]  # thighs vertical, shanks folded up
    contacts, base = scripted(task, [1, 0, 0, 0], kneeling, 0.62 - 0.265 - 0.003)
    np.testing.assert_array_equal(contacts, [1, 1, 1, 1, 0, 0, 0, 0])
    assert not base
    contacts, base = scripted(task, [0, 1, 0, 0], list(DEFAULT_JOINT_POS), 0.12)  # upside down on its back
    assert base and not contacts[4:].any()
    state = np.zeros((1, 45))
    state[0, task.layout.projected_gravity] = [0, 0, 1]
    terminated = task.terminated(torch.tensor(state), base_contact=torch.tensor([base]))
    assert bool(terminated[0])
    assert bool(task.terminated(torch.tensor(state))[0])  # the state-only proxy: upside down is terminal
    assert not bool(task.terminated(torch.tensor(np.eye(1, 45, 8) * -1.0))[0])  # level is not


# ----------------------------------------------------------------------------------------------------------
# Reward, context, observation
# ----------------------------------------------------------------------------------------------------------


def test_each_reward_term_matches_a_hand_computation_and_they_sum_to_the_total(task: AnymalTask) -> None:
    gen = torch.Generator().manual_seed(0)
    state, next_state = (
        torch.randn(2, 45, generator=gen, dtype=torch.float64),
        torch.randn(2, 45, dtype=torch.float64, generator=gen),
    )
    action, previous = (
        torch.randn(2, 12, dtype=torch.float64, generator=gen),
        torch.randn(2, 12, dtype=torch.float64, generator=gen),
    )
    context = task.initial_context(2)
    context.command[:] = torch.tensor([[0.5, -0.2, 0.3], [0.05, 0.0, 0.8]])
    context.previous_action[:] = previous.float()
    context.air_time[:] = torch.tensor([[0.7, 0.0, 0.3, 0.0], [0.9, 0.9, 0.0, 0.0]])
    contacts = torch.tensor([[1, 0, 0, 0, 1, 1, 1, 0], [0, 0, 1, 1, 1, 0, 0, 1]], dtype=torch.float64)
    total, terms = task.reward(state, action, next_state, context=context, contacts=contacts)
    assert set(terms) == set(REWARD_WEIGHTS)
    torch.testing.assert_close(total, sum(terms.values()))
    s, n, dt = state.numpy(), next_state.numpy(), 0.02
    cmd, prev = context.command.double().numpy(), context.previous_action.double().numpy()
    a = action.numpy()
    for i in range(2):
        expected = {
            "track_lin_vel_xy_exp": 1.0 * np.exp(-((cmd[i, 0] - n[i, 0]) ** 2 + (cmd[i, 1] - n[i, 1]) ** 2) / 0.25),
            "track_ang_vel_z_exp": 0.5 * np.exp(-((cmd[i, 2] - n[i, 5]) ** 2) / 0.25),
            "lin_vel_z_l2": -2.0 * n[i, 2] ** 2,
            "ang_vel_xy_l2": -0.05 * (n[i, 3] ** 2 + n[i, 4] ** 2),
            "dof_torques_l2": -2.5e-5 * (n[i, 33:45] ** 2).sum(),
            "dof_acc_l2": -2.5e-7 * (((n[i, 21:33] - s[i, 21:33]) / dt) ** 2).sum(),
            "action_rate_l2": -0.01 * ((a[i] - prev[i]) ** 2).sum(),
            "undesired_contacts": -1.0 * contacts[i, :4].sum().item(),
            "flat_orientation_l2": -5.0 * (n[i, 6] ** 2 + n[i, 7] ** 2),
        }
        # feet: env 0 lands LF (0.7 s) and LH (0.3 s) after flights, RF was in contact; env 1 moves too slowly.
        # The landing step counts as air time too (Isaac Lab's last_air_time), hence + dt.
        expected["feet_air_time"] = 0.5 * ((0.7 + dt - 0.5) + (0.3 + dt - 0.5)) if i == 0 else 0.0
        for name, value in expected.items():
            assert terms[name][i].item() == pytest.approx(value * dt, rel=1e-5, abs=1e-9), (name, i)


def test_context_tracks_air_time_previous_action_and_resamples_commands(task: AnymalTask) -> None:
    gen = torch.Generator().manual_seed(0)
    context = task.initial_context(4, generator=gen)
    assert isinstance(context, AnymalContext) and context.command.abs().max() <= 1.0
    first = context.command.clone()
    feet_down = torch.tensor([[0, 0, 0, 0, 1, 1, 0, 0]] * 4, dtype=torch.float32)
    for step in range(499):
        task.advance_context(context, torch.full((4, 12), float(step)), feet_down, gen)
    torch.testing.assert_close(context.command, first)  # 9.98 s: not yet resampled
    torch.testing.assert_close(context.air_time[:, 2:], torch.full((4, 2), 499 * 0.02), atol=1e-4, rtol=0)
    assert (context.air_time[:, :2] == 0).all() and (context.previous_action == 498).all()
    task.advance_context(context, torch.zeros(4, 12), feet_down, gen)
    assert not torch.equal(context.command, first) and (context.command_time_left == 10.0).all()
    feet = torch.tensor([[[1, 1, 1, 1], [1, 0, 1, 0], [1, 0, 0, 0]]], dtype=torch.float32)
    history = torch.cat([torch.zeros(1, 3, 4), feet], dim=-1)  # thighs never touch
    task.reset_context(context, torch.tensor([1]), gen, history_contacts=history)
    torch.testing.assert_close(context.air_time[1], torch.tensor([0.0, 0.04, 0.02, 0.04]))
    draws = task.initial_context(20000, generator=gen).command
    standing = (draws == 0).all(dim=1).float().mean().item()
    assert 0.015 < standing < 0.025


def test_policy_observation_layout(task: AnymalTask) -> None:
    state = torch.arange(45, dtype=torch.float32).unsqueeze(0)
    context = task.initial_context(1)
    context.command[:] = torch.tensor([[-1.0, -2.0, -3.0]])
    context.previous_action[:] = -torch.arange(12.0)
    obs = task.policy_observation(state, context=context)
    assert obs.shape == (1, 48) and task.observation_dim == 48
    torch.testing.assert_close(obs[0, :9], state[0, :9])
    torch.testing.assert_close(obs[0, 9:12], torch.tensor([-1.0, -2.0, -3.0]))
    torch.testing.assert_close(obs[0, 12:36], state[0, 9:33])
    torch.testing.assert_close(obs[0, 36:], -torch.arange(12.0))
    with pytest.raises(ValueError, match="context"):
        task.reward(state, torch.zeros(1, 12), state)
    assert len(CONTACT_NAMES) == task.contact_dim == 8


# ----------------------------------------------------------------------------------------------------------
# Vectorized env and a tiny real collection
# ----------------------------------------------------------------------------------------------------------


def test_vec_env_steps_resets_and_reports_contacts(task: AnymalTask) -> None:
    env = make_vec_env(task, 3, seed=0)
    assert env.get_observations()["policy"].shape == (3, 48)
    env.episode_length_buf[:] = torch.tensor([0, 0, task.episode_length - 1])
    _, rewards, dones, extras = env.step(torch.zeros(3, 12))
    transition = extras["transition"]
    assert transition.contacts.shape == transition.next_contacts.shape == (3, 8)
    assert dones.tolist() == [0, 0, 1] and extras["time_outs"].tolist() == [False, False, True]
    assert "/reward/track_lin_vel_xy_exp" in extras["log"] and torch.isfinite(rewards).all()
    assert (env.context.previous_action[:2] == 0).all() and env.episode_length_buf.tolist() == [1, 1, 0]
    env.close()


@pytest.mark.slow
def test_tiny_collection_records_contacts_and_terminations(tmp_path: Path) -> None:
    config = CollectConfig(
        task="anymal", num_envs=4, iterations=2, num_steps_per_env=40, max_segment_length=30, tensorboard=False
    )
    summary = collect(config, tmp_path)
    dataset = TrajectoryDataset.open(tmp_path / "dataset")
    assert summary["transitions"] == dataset.num_transitions == 320
    assert dataset.meta.contact_dim == 8 and dataset.meta.state_dim == 45 and dataset.meta.has_termination
    assert dataset.segment_lengths.max() <= 30
    contacts = np.concatenate([dataset.segment(i)["contacts"] for i in range(dataset.num_segments)])
    assert set(np.unique(contacts)) <= {0.0, 1.0} and contacts[:, 4:].mean() > 0.2
    for i in range(dataset.num_segments):
        segment = dataset.segment(i)
        assert not segment["terminated"][:-1].any() and not segment["actions"][-1].any()
    # behaviour.jsonl carries each reward term's per-step mean, and the terms add up to the step reward.
    rows = [json.loads(line) for line in (tmp_path / "behaviour.jsonl").read_text().splitlines()]
    for row in rows:
        terms = {key: value for key, value in row.items() if key.startswith("reward/")}
        assert set(terms) == {f"reward/{name}" for name in REWARD_WEIGHTS}
        assert abs(sum(terms.values()) - row["mean_step_reward"]) < 1e-6  # float64 means of the same 40 steps


def test_shipped_anymal_configs_have_the_documented_sizes() -> None:
    quick = load_config(CollectConfig, ROOT / "configs" / "anymal" / "collect.yaml")
    paper = load_config(CollectConfig, ROOT / "configs" / "anymal" / "collect_paper.yaml")
    assert quick.task == paper.task == "anymal" and quick.max_segment_length == paper.max_segment_length == 200
    assert 95_000 <= quick.total_transitions <= 110_000
    assert paper.total_transitions == 6_000_000
