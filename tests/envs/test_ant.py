"""AntTask against gymnasium's own Ant-v5 on real simulator transitions (random actions)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from envs import make_task

STEPS = 400


@pytest.fixture(scope="module")
def transitions() -> dict[str, np.ndarray]:
    """400 random-action steps of Ant-v5 (with resets), with gymnasium's reward, info terms and flags."""
    task = make_task("ant")
    env = task.make_env(seed=0)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    rows: dict[str, list] = {k: [] for k in ("s", "a", "s2", "r", "fwd", "ctrl", "contact", "healthy", "term")}
    for _ in range(STEPS):
        action = rng.uniform(-1.0, 1.0, size=8)
        next_obs, reward, terminated, truncated, info = env.step(action)
        for key, value in zip(
            rows,
            (
                obs,
                action,
                next_obs,
                reward,
                info["x_velocity"],
                info["reward_ctrl"],
                info["reward_contact"],
                info["reward_survive"],
                terminated,
            ),
            strict=True,
        ):
            rows[key].append(value)
        obs = env.reset()[0] if terminated or truncated else next_obs
    data = {k: np.asarray(v) for k, v in rows.items()}
    assert data["term"].any(), "the random policy should terminate at least once in 400 steps"
    return data


def _reward(data: dict[str, np.ndarray]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    task = make_task("ant")
    as_t = lambda x: torch.as_tensor(x, dtype=torch.float32)  # noqa: E731  # float32, as the dataset stores
    return task.reward(as_t(data["s"]), as_t(data["a"]), as_t(data["s2"]))


def test_exact_reward_terms_match_gymnasium(transitions: dict[str, np.ndarray]) -> None:
    total, terms = _reward(transitions)
    # Tolerance 1e-5: inputs are rounded to float32 (as in the dataset); the terms are sums of <= 78 squares
    # of values <= 1 (contact) or 8 squares <= 1 (ctrl), so float32 rounding stays below ~1e-6.
    np.testing.assert_allclose(terms["ctrl"], transitions["ctrl"], atol=1e-5)
    np.testing.assert_allclose(terms["contact"], transitions["contact"], atol=1e-5)
    np.testing.assert_array_equal(terms["healthy"].numpy(), transitions["healthy"])
    # The total differs from gymnasium's only by the forward-velocity approximation.
    np.testing.assert_allclose(total - terms["forward"], transitions["r"] - transitions["fwd"], atol=1e-5)
    torch.testing.assert_close(total, sum(terms.values()))


def test_forward_reward_approximates_torso_displacement(transitions: dict[str, np.ndarray]) -> None:
    _, terms = _reward(transitions)
    error = terms["forward"].numpy() - transitions["fwd"]
    rmse = float(np.sqrt(np.mean(error**2)))
    corr = float(np.corrcoef(terms["forward"].numpy(), transitions["fwd"])[0, 1])
    # (x_after - x_before) / dt is not a function of the state; the trapezoid of qvel[0] measured
    # RMSE ~0.07 m/s, corr ~0.99 on random actions (docstring of AntTask). Bounds leave margin for seeds.
    assert rmse < 0.12, rmse
    assert corr > 0.98, corr


def test_termination_matches_gymnasium(transitions: dict[str, np.ndarray]) -> None:
    task = make_task("ant")
    terminated = task.terminated(torch.as_tensor(transitions["s2"], dtype=torch.float32))
    np.testing.assert_array_equal(terminated.numpy(), transitions["term"])


def test_termination_height_rule_and_non_finite_states() -> None:
    task = make_task("ant")
    states = torch.zeros(5, task.state_dim)
    states[:, task.layout.torso_height] = torch.tensor([[0.1], [0.2], [0.6], [1.0], [1.1]])
    assert task.terminated(states).tolist() == [True, False, False, False, True]
    states[2, task.layout.joint_vel.start] = float("nan")
    assert task.terminated(states)[2]


def test_shapes_are_checked() -> None:
    task = make_task("ant")
    with pytest.raises(ValueError, match=r"action must have shape \(N, 8\), got \(3, 7\)"):
        task.reward(torch.zeros(3, 105), torch.zeros(3, 7), torch.zeros(3, 105))


def test_policy_observation_is_the_state() -> None:
    task = make_task("ant")
    state = torch.randn(4, task.state_dim)
    assert torch.equal(task.policy_observation(state), state)
    assert task.observation_dim == 105


def test_set_state_then_step_reproduces_the_stored_next_state(transitions: dict[str, np.ndarray]) -> None:
    task = make_task("ant")
    env = task.make_env(seed=1)
    states = transitions["s"].astype(np.float32)
    next_states = transitions["s2"].astype(np.float32)
    errors = []
    for t in range(0, STEPS, 7):
        task.set_state(env, states[t])
        obs, *_ = env.step(transitions["a"][t])
        errors.append(np.abs(obs - next_states[t]).max())
    # Tolerance 1e-4: the start state is rounded to float32 (values up to ~10, so ~1e-6) and MuJoCo's
    # constraint-solver warm start differs from the original run; measured max error ~1e-6. A wrong row or
    # action gives errors >= 1e-2.
    assert max(errors) < 1e-4, max(errors)
    with pytest.raises(ValueError, match=r"shape \(105,\)"):
        task.set_state(env, states[0, :10])
