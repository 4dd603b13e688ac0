"""SimulatorBackend: batched simulators and the per-env loop give identical numbers; the freeze after termination."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from envs import make_task
from envs.sim import batched_gym
from envs.sim.batched_gym import BatchedGymStepper
from envs.sim.make import make_vec_env
from envs.sim.stepping import GymStepper
from envs.tasks.task import Task
from mopo.evaluation.backends import SimulatorBackend
from worldmodel.data.normalizer import Normalizer
from worldmodel.data.windows import Batch

NUM_ENVS, HISTORY, HORIZON = 4, 3, 8


def identity_normalizer(task: Task) -> Normalizer:
    dim, actions = task.state_dim, task.action_dim
    return Normalizer(torch.zeros(dim), torch.ones(dim), torch.zeros(actions), torch.ones(actions))


def start_histories(task: Task) -> Batch:
    """Histories whose last rows are states of a simulator after 5 random steps; env 0 lies on its side."""
    env = make_vec_env(task, NUM_ENVS, seed=4)
    generator = torch.Generator().manual_seed(4)
    for _ in range(5):
        env.step(torch.rand(NUM_ENVS, task.action_dim, generator=generator) * 2 - 1)
    states = torch.as_tensor(env.stepper.states, dtype=torch.float32)
    env.close()
    if task.name == "anymal":
        states[0, task.layout.projected_gravity] = torch.tensor([0.98, 0.0, -0.2])  # tilted past the limit
    rows = states[:, None].repeat(1, HISTORY, 1)
    actions = torch.zeros(NUM_ENVS, HISTORY, task.action_dim)
    return Batch(rows, actions, None, None, torch.arange(NUM_ENVS))


def roll(backend: SimulatorBackend, histories: Batch, task: Task) -> dict[str, torch.Tensor]:
    """States (H + 1, N, D), terminated (H, N), contacts (H, N, C) or rewards (H, N) under seeded random actions."""
    generator = torch.Generator().manual_seed(7)
    states, terminated, extra = [backend.reset(histories)], [], []
    for _ in range(HORIZON):
        step = backend.step(torch.rand(NUM_ENVS, task.action_dim, generator=generator) * 2 - 1)
        states.append(step.next_state)
        terminated.append(step.terminated)
        extra.append(step.contacts if step.contacts is not None else step.extras["native_reward"])
    backend.close()
    return {"states": torch.stack(states), "terminated": torch.stack(terminated), "extra": torch.stack(extra)}


def test_batched_anymal_simulator_equals_the_per_env_loop_exactly() -> None:
    task = make_task("anymal")
    histories = start_histories(task)
    normalizer = identity_normalizer(task)
    per_env = SimulatorBackend(task, NUM_ENVS, normalizer, seed=2, batched=False)
    batched = SimulatorBackend(task, NUM_ENVS, normalizer, seed=2)
    assert batched.batched and not per_env.batched  # the default batches where the task can
    looped, together = roll(per_env, histories, task), roll(batched, histories, task)
    # exact: both make the same MuJoCo calls (mujoco.rollout from the same full physics state, zero warm start)
    for name in looped:
        assert torch.equal(looped[name], together[name]), name
    assert together["terminated"][0, 0] and not together["terminated"][:, 1:].any()
    # the env that terminated keeps its terminal state and contacts although the batched simulator steps it
    assert (together["states"][2:, 0] == together["states"][1, 0]).all()
    assert (together["extra"][1:, 0] == together["extra"][0, 0]).all()
    assert not torch.equal(together["states"][1, 1], together["states"][2, 1])


@pytest.mark.skipif(not batched_gym.AVAILABLE, reason="mujoco.batch is new in MuJoCo 4.1")
@pytest.mark.parametrize("name", ["ant27", "halfcheetah"])
def test_batched_gymnasium_simulator_equals_the_per_env_loop_exactly(name: str) -> None:
    task = make_task(name)
    histories = start_histories(task)
    normalizer = identity_normalizer(task)
    per_env = SimulatorBackend(task, NUM_ENVS, normalizer, seed=2, batched=False)
    batched = SimulatorBackend(task, NUM_ENVS, normalizer, seed=2)
    assert isinstance(batched.stepper, BatchedGymStepper) and isinstance(per_env.stepper, GymStepper)
    looped, together = roll(per_env, histories, task), roll(batched, histories, task)
    # exact: the same mj_step calls on the same integration state (warm start included), gymnasium's arithmetic
    for key in looped:
        assert torch.equal(looped[key], together[key]), key
    np.testing.assert_array_equal(together["states"][0].numpy(), histories.states[:, -1].numpy())


def test_gymnasium_tasks_step_per_env_and_refuse_batched() -> None:
    task = make_task("ant")
    normalizer = identity_normalizer(task)
    with pytest.raises(ValueError, match=r"batched physics side.*use batched=False"):
        SimulatorBackend(task, NUM_ENVS, normalizer, batched=True)
    histories = start_histories(task)
    first = roll(SimulatorBackend(task, NUM_ENVS, normalizer, seed=2), histories, task)
    again = roll(SimulatorBackend(task, NUM_ENVS, normalizer, seed=2, batched=False), histories, task)
    for name in first:
        assert torch.equal(first[name], again[name]), name
    np.testing.assert_array_equal(first["states"][0].numpy(), histories.states[:, -1].numpy())
