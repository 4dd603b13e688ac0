"""Every built-in task against its own simulator, on real random-action steps: the contract of ``envs.task.Task``.

One parametrized file checks what all tasks promise (DESIGN.md: one reward and termination for the simulator and
the imagination): shapes and layout, ``set_state`` round trips, reward terms that sum to the total and match the
simulator's own reward terms, termination equal to the simulator's, and batched results equal to row-by-row ones.
Task-specific facts (which gymnasium info key holds which term, what the simulator feeds the reward) are in
:data:`SIMULATOR_TERMS` and :func:`step_keywords`, nowhere else. ANYmal's batched simulator computes its reward
with the task's own function, so there "the simulator's own reward" is an implementation written apart from the
task, in NumPy from MuJoCo's data and Isaac Lab's reward table (``tests/envs/anymal_reference.py``), fed the
simulator's physics states of every step (:func:`physics_snapshot`).
"""

from __future__ import annotations

import copy
import dataclasses
import importlib.metadata
from typing import Any

import gymnasium
import numpy as np
import pytest
import torch

from envs.batched_sim import BatchedSim
from envs.task import ENTRY_POINT_GROUP, Task, make_task, task_names
from tests.envs.anymal_reference import ReferenceReward

BUILTIN_TASKS = ("ant", "ant27", "anymal", "halfcheetah")
STEPS = 300

SIMULATOR_TERMS: dict[str, dict[str, str]] = {
    "ant": {"ctrl": "reward_ctrl", "contact": "reward_contact", "healthy": "reward_survive"},
    "ant27": {"ctrl": "reward_ctrl", "healthy": "reward_survive"},
    "halfcheetah": {"forward": "reward_forward", "ctrl": "reward_ctrl"},
}
"""Task -> {our term: gymnasium info key of the same quantity}, for tasks on gymnasium's MuJoCo envs; each is exact."""
APPROXIMATE_TERMS: dict[str, dict[str, str]] = {
    "ant": {"forward": "reward_forward"},
    "ant27": {"forward": "reward_forward"},
}
"""Task -> {our term: info key} where our term approximates gymnasium's (AntTask docstring: torso displacement)."""


def step_keywords(task: Task, env: gymnasium.Env, info: dict, context: Any) -> tuple[dict, dict]:
    """The keywords of ``task.reward`` and ``task.terminated`` that the simulator used for the step just taken.

    ``context`` is the task context before the step. Gymnasium tasks need none; ANYmal's batched simulator feeds
    the context, the next state's contacts and its base contact (envs/batched_sim.py, ``advance``).
    """
    if task.name != "anymal":
        return {}, {}
    base_contact = task.physics_base_contact(env.unwrapped.sim.sensordata)  # type: ignore[attr-defined]
    contacts = torch.as_tensor(info["contacts"], dtype=torch.float64)[None]
    return {"context": context, "contacts": contacts}, {"base_contact": torch.as_tensor(base_contact)}


def physics_snapshot(env: gymnasium.Env) -> tuple[np.ndarray, np.ndarray] | None:
    """The full physics state and the last sensor values of a batched simulator (ANYmal's ``BatchedTaskEnv``), copied;
    None for gymnasium envs, whose own reward the info keys carry."""
    sim = getattr(env.unwrapped, "sim", None)
    return (sim.states[0].copy(), sim.sensordata[0].copy()) if isinstance(sim, BatchedSim) else None


def simulator_context(env: gymnasium.Env) -> Any:
    """A copy of the simulator's task context before a step (None for gymnasium envs, which have none)."""
    return copy.deepcopy(getattr(env.unwrapped, "context", None))


def concat(values: list[Any]) -> Any:
    """Row-wise concatenation of per-step keyword values: tensors, context dataclasses of tensors, or None."""
    if values[0] is None:
        return None
    if isinstance(values[0], torch.Tensor):
        return torch.cat(values)
    return type(values[0])(
        **{f.name: torch.cat([getattr(v, f.name) for v in values]) for f in dataclasses.fields(values[0])}
    )


def batch_keywords(rows: list[dict]) -> dict:
    """Per-step keyword dicts -> one keyword dict over all steps."""
    return {key: concat([row[key] for row in rows]) for key in rows[0]} if rows else {}


@dataclasses.dataclass
class Rollout:
    """Random-action simulator steps (with resets) of one task, float64 NumPy unless noted."""

    task: Task
    states: np.ndarray
    actions: np.ndarray
    next_states: np.ndarray
    rewards: np.ndarray
    terminated: np.ndarray
    infos: list[dict]
    reward_keywords: list[dict]
    terminated_keywords: list[dict]
    physics: list[tuple[np.ndarray, np.ndarray, np.ndarray] | None]
    """Per step: the batched simulator's physics state before and after it and the sensors after (None else)."""
    resets: np.ndarray
    """(STEPS,) bool: the env was reset after the step."""


_ROLLOUTS: dict[str, Rollout] = {}


def rollout(name: str) -> Rollout:
    """``STEPS`` random-action steps of ``name``'s simulator (seed 0), computed once per test session."""
    if name in _ROLLOUTS:
        return _ROLLOUTS[name]
    task = make_task(name)
    env = task.make_env(seed=0)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    low, high = env.action_space.low, env.action_space.high
    keys = ("s", "a", "s2", "r", "term", "info", "rkw", "tkw", "physics", "reset")
    rows: dict[str, list] = {key: [] for key in keys}
    for _ in range(STEPS):
        action = rng.uniform(low, high)
        context = simulator_context(env)
        state, before = task.state_from_env(env, obs), physics_snapshot(env)
        obs, reward, terminated, truncated, info = env.step(action)
        reward_kw, terminated_kw = step_keywords(task, env, info, context)
        after = physics_snapshot(env)
        physics = None if before is None or after is None else (before[0], *after)
        reset = terminated or truncated
        values = (
            *(state, action, task.state_from_env(env, obs), reward, terminated, info),
            *(reward_kw, terminated_kw, physics, reset),
        )
        for key, value in zip(keys, values, strict=True):
            rows[key].append(value)
        if reset:
            obs, _ = env.reset()
    env.close()
    _ROLLOUTS[name] = Rollout(
        task,
        *(np.asarray(rows[key]) for key in ("s", "a", "s2", "r", "term")),
        rows["info"],
        rows["rkw"],
        rows["tkw"],
        rows["physics"],
        np.asarray(rows["reset"]),
    )
    return _ROLLOUTS[name]


def as_tensor(array: np.ndarray) -> torch.Tensor:
    return torch.as_tensor(array, dtype=torch.float32)  # float32, as the dataset stores states and actions


def batched_reward(data: Rollout) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    keywords = batch_keywords(data.reward_keywords)
    return data.task.reward(as_tensor(data.states), as_tensor(data.actions), as_tensor(data.next_states), **keywords)


def reference_terms(data: Rollout) -> dict[str, np.ndarray]:
    """The reference's weighted terms (STEPS,) of every recorded step, from the simulator's physics states, the
    applied actions and the commands it reported, reset where the simulator was."""
    reference = ReferenceReward(data.task.model)  # type: ignore[attr-defined]  # a batched task has its MjModel
    rows = []
    for physics, action, info, reset in zip(data.physics, data.actions, data.infos, data.resets, strict=True):
        assert physics is not None, f"{data.task.name}: its simulator exposes no physics state"
        applied = np.clip(action, -data.task.action_limit, data.task.action_limit)  # type: ignore[attr-defined]
        rows.append(reference.step(*physics, applied, info["command"]))
        if reset:
            reference.reset()
    return {term: np.array([row[term] for row in rows]) for term in rows[0]}


parametrize_tasks = pytest.mark.parametrize("name", BUILTIN_TASKS)


def test_every_builtin_entry_point_is_checked_here() -> None:
    names = set(task_names())
    missing = set(BUILTIN_TASKS) - names
    assert not missing, (
        f"built-in tasks {missing} have no entry point in {ENTRY_POINT_GROUP!r}: reinstall (pip install -e .)"
    )
    points = importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)
    builtin = {point.name for point in points if point.module.startswith("envs.")}
    assert builtin <= set(BUILTIN_TASKS), f"add {builtin - set(BUILTIN_TASKS)} to BUILTIN_TASKS"


@parametrize_tasks
def test_shapes_and_layout(name: str) -> None:
    data = rollout(name)
    task = data.task
    assert task.name == name
    assert task.layout.dim == task.state_dim and sum(task.layout.size(k) for k in task.layout.slices) == task.state_dim
    assert data.states.shape == data.next_states.shape == (STEPS, task.state_dim)
    assert data.actions.shape == (STEPS, task.action_dim)
    low, high = task.action_bounds()
    assert low.shape == high.shape == (task.action_dim,) and bool((low < high).all())
    context = batch_keywords(data.reward_keywords).get("context")
    observation = task.policy_observation(as_tensor(data.states), context=context)
    assert observation.shape == (STEPS, task.observation_dim) and torch.isfinite(observation).all()
    context = task.initial_context(3)
    assert task.policy_observation(torch.zeros(3, task.state_dim), context=context).shape == (3, task.observation_dim)
    if task.contact_dim:
        assert data.reward_keywords[0]["contacts"].shape == (1, task.contact_dim)
    env = task.make_env()
    if hasattr(env.unwrapped, "dt"):  # gymnasium's MuJoCo envs: frame_skip * timestep
        assert env.unwrapped.dt == pytest.approx(task.dt)
    if env.spec is not None:  # made by gymnasium.make, with its time limit
        assert env.spec.max_episode_steps == task.episode_length
    env.close()


OUTPUT_SLICES: dict[str, tuple[str, ...]] = {
    "ant": ("contact_forces",),
    "ant27": (),
    "anymal": ("joint_torque",),
    "halfcheetah": ("step_x_velocity",),
}
"""Task -> state slices that are outputs of a step (forces, torques, displacements): ``set_state`` cannot set them."""
SET_STATE_READ_BACK = {"anymal"}
"""Tasks whose ``set_state`` fills in what the state lacks by a rule (ANYmal: yaw 0, height from the lowest foot), so
stepping from it differs from the original run; their simulator exposes its state (``BatchedTaskEnv.state``)."""


def settable(task: Task) -> np.ndarray:
    """Bool mask (D,) of the state dims ``set_state`` sets (all but :data:`OUTPUT_SLICES`)."""
    mask = np.ones(task.state_dim, dtype=bool)
    for part in OUTPUT_SLICES[task.name]:
        mask[task.layout.slices[part]] = False
    return mask


@pytest.mark.parametrize("name", sorted(SET_STATE_READ_BACK))
def test_set_state_reads_back(name: str) -> None:
    data = rollout(name)
    task, mask = data.task, settable(data.task)
    env = task.make_env(seed=1)
    for t in range(0, STEPS, 11):
        state = data.next_states[t]
        task.set_state(env, state)
        read = env.unwrapped.state  # type: ignore[attr-defined]  # BatchedTaskEnv's current task state
        # Tolerance 1e-9: the base-frame velocities go through a rotation and back (float64).
        np.testing.assert_allclose(read[mask], state[mask], atol=1e-9)
    env.close()


@pytest.mark.parametrize("name", [name for name in BUILTIN_TASKS if name not in SET_STATE_READ_BACK])
def test_set_state_then_step_reproduces_the_simulator(name: str) -> None:
    data = rollout(name)
    task = data.task
    env = task.make_env(seed=1)
    errors = []
    for t in range(0, STEPS, 11):
        task.set_state(env, data.states[t].astype(np.float32))
        obs, *_ = env.step(data.actions[t])
        errors.append(np.abs(task.state_from_env(env, obs) - data.next_states[t]).max())
    env.close()
    # Tolerance 1e-4 (as in tests/envs/test_ant.py): the start state is rounded to float32 (values up to ~10, so
    # ~1e-6) and MuJoCo's solver warm start differs from the original run. A wrong slice, row or action gives
    # errors >= 1e-2.
    assert max(errors) < 1e-4, max(errors)
    with pytest.raises(ValueError, match=rf"shape \({task.state_dim},\)"):
        task.set_state(env, data.states[0, :3])


@parametrize_tasks
def test_reward_terms_sum_to_the_total_and_match_the_simulator(name: str) -> None:
    data = rollout(name)
    total, terms = batched_reward(data)
    torch.testing.assert_close(total, torch.stack(list(terms.values())).sum(dim=0))
    assert total.shape == (STEPS,) and all(term.shape == (STEPS,) for term in terms.values())
    exact = SIMULATOR_TERMS.get(name, {})
    approximate = APPROXIMATE_TERMS.get(name, {})
    for term, key in exact.items():
        # Tolerance 1e-5: inputs are rounded to float32 (as in the dataset); every term is a velocity or a sum of
        # <= 78 squares of values <= 1, so float32 rounding stays below ~1e-6.
        np.testing.assert_allclose(terms[term], [info[key] for info in data.infos], atol=1e-5, err_msg=term)
    simulator_rewards = data.rewards
    if exact or approximate:
        assert set(terms) == set(exact) | set(approximate), "every term is compared with the simulator's"
    else:  # ANYmal: the batched simulator's reward is the task's own; compare with the reference, term by term
        reference = reference_terms(data)
        assert set(reference) == set(terms), "every term is compared with the reference's"
        for term, values in terms.items():
            # Tolerance: the task reads float32 states (as the dataset stores them), the reference MuJoCo's float64.
            np.testing.assert_allclose(values, reference[term], rtol=1e-5, atol=1e-7, err_msg=term)
            assert np.abs(reference[term]).max() > 0, f"{term} never moved in {STEPS} random steps"
        simulator_rewards = np.sum(list(reference.values()), axis=0)
    shift = sum((terms[term] for term in approximate), torch.zeros(STEPS))
    simulator_shift = np.sum([[info[key] for info in data.infos] for key in approximate.values()], axis=0)
    # Tolerance: float32 rounding of the inputs as above, relative for ANYmal's larger terms.
    np.testing.assert_allclose(total - shift, simulator_rewards - simulator_shift, rtol=1e-5, atol=1e-5)
    for term, key in approximate.items():
        simulator = np.array([info[key] for info in data.infos])
        rmse = float(np.sqrt(np.mean((terms[term].numpy() - simulator) ** 2)))
        # The torso displacement over a step is not a function of the state; the trapezoid of qvel[0] measured
        # RMSE ~0.07 m/s on random actions (AntTask docstring). Same bound as tests/envs/test_ant.py.
        assert rmse < 0.12, (term, rmse)
    # what a dataset cannot replay (mopo reward-replay) is named, and names reward terms
    assert set(data.task.drawn_context_terms) <= set(terms)
    assert bool(data.task.drawn_context_terms) == bool(data.task.drawn_context)


@parametrize_tasks
def test_termination_matches_the_simulator(name: str) -> None:
    data = rollout(name)
    task = data.task
    keywords = batch_keywords(data.terminated_keywords)
    terminated = task.terminated(as_tensor(data.next_states), **keywords)
    assert terminated.dtype == torch.bool and terminated.shape == (STEPS,)
    np.testing.assert_array_equal(terminated.numpy(), data.terminated)
    if task.has_termination:  # the comparison above saw both outcomes
        assert data.terminated.any(), f"no termination in {STEPS} random steps: lengthen the rollout"
    else:
        assert not data.terminated.any()
        assert not task.terminated(torch.randn(5, task.state_dim) * 10).any()


@parametrize_tasks
def test_batched_reward_and_termination_equal_row_by_row(name: str) -> None:
    data = rollout(name)
    task = data.task
    total, terms = batched_reward(data)
    terminated = task.terminated(as_tensor(data.next_states), **batch_keywords(data.terminated_keywords))
    states, actions, next_states = as_tensor(data.states), as_tensor(data.actions), as_tensor(data.next_states)
    for t in range(0, STEPS, 13):
        row_total, row_terms = task.reward(
            states[t : t + 1], actions[t : t + 1], next_states[t : t + 1], **data.reward_keywords[t]
        )
        # Tolerance: the same float32 operations on one row or many; only summation order may differ.
        torch.testing.assert_close(row_total, total[t : t + 1], rtol=1e-6, atol=1e-6)
        for term, value in row_terms.items():
            torch.testing.assert_close(value, terms[term][t : t + 1], rtol=1e-6, atol=1e-6)
        row_terminated = task.terminated(next_states[t : t + 1], **data.terminated_keywords[t])
        assert bool(row_terminated[0]) == bool(terminated[t])
