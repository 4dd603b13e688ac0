"""What the gymnasium robots (Ant, HalfCheetah) share with the batched gymnasium stepper
(:mod:`envs.sim.batched_gym`): the physics read off ``MjData`` for M envs and gymnasium's reset noise."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class GymPhysics:
    """What a gymnasium env reads off its ``MjData`` for M envs at one moment (NumPy float64 copies).

    Attributes:
        qpos: Generalized positions. Shape: (M, nq).
        qvel: Generalized velocities. Shape: (M, nv).
        xpos: Body positions as the last MuJoCo call left them (after a step: its last integration stage, as
            ``mj_step`` leaves ``data.xpos``; after a reset or ``set_state``: those of qpos). Shape: (M, nbody, 3).
    """

    qpos: np.ndarray
    qvel: np.ndarray
    xpos: np.ndarray


def gym_reset_noise(
    rng: np.random.Generator, init_qpos: np.ndarray, init_qvel: np.ndarray, scale: float
) -> tuple[np.ndarray, np.ndarray]:
    """The ``reset_model`` draws of gymnasium's Ant-v5 and HalfCheetah-v5, in their order: qpos (nq,) uniform in
    ``init_qpos +- scale``, then qvel (nv,) = ``init_qvel + scale * N(0, 1)``."""
    qpos = init_qpos + rng.uniform(low=-scale, high=scale, size=len(init_qpos))
    qvel = init_qvel + scale * rng.standard_normal(len(init_qvel))
    return qpos, qvel
