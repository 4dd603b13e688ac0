"""Where the supported rsl-rl-lib releases (5.0 to 5.5.x and 6.x) differ for this project, in one place.

Three differences matter to :mod:`mopo.policy.runner` and :mod:`mopo.policy.train`:

- ``PPO.update()`` returns the mean losses in 5.x and ``(losses, stats)`` in 6.x, whose ``entropy`` is the
  entropy loss (minus the mean entropy) where 5.x reports the mean entropy (:func:`update_losses`).
- ``OnPolicyRunner.learn`` starts at ``current_learning_iteration`` in 5.x and one past it in 6.x (where it is
  ``None`` before the first iteration); ``load()`` sets it from a checkpoint's ``iter``, so what a checkpoint
  stores decides where a resumed run continues (:func:`checkpoint_iteration`).
- ``MLPModel.as_onnx`` takes ``verbose`` up to 5.5.1 and nothing from 5.5.2 on (:func:`onnx_module`); a patch
  release changed it, so the signature is asked rather than the version.
"""

from __future__ import annotations

import importlib.metadata
import inspect

from rsl_rl.models import MLPModel
from torch import nn

RSL_RL_VERSION = importlib.metadata.version("rsl-rl-lib")
"""The installed rsl-rl-lib release."""
RSL_RL_MAJOR = int(RSL_RL_VERSION.split(".")[0])
"""Its major version: 5 or 6."""
if RSL_RL_MAJOR not in (5, 6):
    raise ImportError(f"rsl-rl-lib {RSL_RL_VERSION} is installed; this project needs 5.x or 6.x (pip install -e .)")


def update_losses(result: dict[str, float] | tuple[dict[str, float], dict[str, float]]) -> dict[str, float]:
    """The mean losses of one ``PPO.update()`` call in 5.x's terms (``entropy``: the mean policy entropy)."""
    if RSL_RL_MAJOR >= 6:
        losses, _stats = result
        return {name: -value if name == "entropy" else value for name, value in losses.items()}
    assert isinstance(result, dict), f"rsl-rl {RSL_RL_VERSION} PPO.update() returned {type(result).__name__}"
    return result


def checkpoint_iteration(iterations_done: int) -> int | None:
    """The ``iter`` to store so that ``load()`` makes the next ``learn()`` run iteration index ``iterations_done``."""
    if RSL_RL_MAJOR >= 6:
        return iterations_done - 1 if iterations_done > 0 else None
    return iterations_done


def onnx_module(policy: MLPModel) -> nn.Module:
    """rsl-rl's ONNX-exportable copy of ``policy`` (``as_onnx``), built quietly where the release can."""
    if "verbose" in inspect.signature(policy.as_onnx).parameters:
        return policy.as_onnx(verbose=False)  # type: ignore[call-arg]  # 5.0 to 5.5.1 require the argument
    return policy.as_onnx()  # type: ignore[call-arg]  # 5.5.2 and later take no argument
