"""BatchedGymStepper: the same numbers as gymnasium's own per-env ``env.step`` (GymStepper), bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco.batch", reason="mujoco.batch is new in MuJoCo 4.1")

from envs import make_task
from envs.sim.batched_gym import BatchedGymStepper, BatchedGymTask
from envs.sim.stepping import GymStepper, SimStep, TaskStepper
from envs.tasks.task import Task

NUM_ENVS, STEPS, TIME_LIMIT = 4, 50, 30
FIELDS = ("next_states", "rewards", "terminated", "time_limit")


def short_episodes(name: str) -> Task:
    """The task with a 30-step time limit (both steppers' envs come from its ``make_env``)."""
    task_type = type(make_task(name))
    return type(f"Short{task_type.__name__}", (task_type,), {"episode_length": TIME_LIMIT})()


def drive(stepper: TaskStepper, task: Task) -> list[SimStep]:
    """50 seeded random-action steps with an inactive env on some steps, a plain reset of two envs (their own
    generators continue) and a ``set_states`` into states of the run (env 0, on Ant: falling at 0.25 m)."""
    generator = np.random.default_rng(5)
    results = []
    for t in range(STEPS):
        actions = generator.uniform(-1.0, 1.0, (NUM_ENVS, task.action_dim))
        active = np.arange(NUM_ENVS) != t % 7  # env t % 7 sits out when t % 7 < NUM_ENVS
        results.append(stepper.step(actions, active))
        if t == 12:
            stepper.reset(np.array([3, 1]))
        if t == 20:
            states = stepper.states[[2, 1]].copy()
            if "torso_height" in task.layout.slices:
                states[0, task.layout.torso_height] = 0.25
                states[0, task.layout.torso_lin_vel] = [0.0, 0.0, -3.0]
            stepper.set_states(np.array([0, 3]), states)
    stepper.close()
    return results


@pytest.mark.parametrize("name", ["ant27", "halfcheetah"])
def test_batched_gym_stepper_equals_gymnasium_per_env_exactly(name: str) -> None:
    task = short_episodes(name)
    per_env, batched = GymStepper(task, NUM_ENVS, seed=3), BatchedGymStepper(task, NUM_ENVS, seed=3)
    np.testing.assert_array_equal(batched.states, per_env.states)  # seeded resets: gymnasium's draws
    np.testing.assert_array_equal(batched.action_low, per_env.action_low)
    np.testing.assert_array_equal(batched.action_high, per_env.action_high)
    looped, together = drive(per_env, task), drive(batched, task)
    # exact: the same mj_step calls on the same full integration state (warm start included), and gymnasium's
    # reward and observation arithmetic in its order
    for t, (expected, actual) in enumerate(zip(looped, together, strict=True)):
        for field in FIELDS:
            np.testing.assert_array_equal(getattr(actual, field), getattr(expected, field), f"{field}, step {t}")
        assert actual.contacts is None and expected.contacts is None
    time_limits = np.stack([result.time_limit for result in together])
    assert time_limits.any() and not time_limits[: TIME_LIMIT - 1].any()
    if name == "ant27":  # the env put into a fall terminates, in both
        assert np.stack([result.terminated for result in together])[21:, 0].any()
    assert not np.array_equal(together[-1].next_states, together[-2].next_states)


def test_ant_with_contact_forces_has_no_batched_gym_side() -> None:
    task = make_task("ant")
    assert not isinstance(task, BatchedGymTask)  # cfrc_ext needs mj_rnePostConstraint per env (envs/sim/batched_gym.py)
    with pytest.raises(ValueError, match=r"'ant' is not an envs\.sim\.batched_gym\.BatchedGymTask"):
        BatchedGymStepper(task, NUM_ENVS)
