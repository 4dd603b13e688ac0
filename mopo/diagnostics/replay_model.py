"""The task reward on a world model's open-loop predictions of the data's actions, per band of forecast steps.

The model is rolled out from real histories with the data's actions, as ``mopo eval-wm`` rolls it
(:func:`worldmodel.truncation.rollout.autoregressive_rollout` over windows of ``history + horizon`` rows of held-out
segments, its point prediction :func:`worldmodel.evaluation.evaluate.point_prediction`). Forecast step i predicts row
``history + i - 1`` from the model's previous prediction (the real last history row at i = 1) and the data action of row
``history + i - 2``; its reward is ``task.reward`` of that predicted transition with the contact head's flags
(:func:`mopo.imagination.step.contacts_from_head`, the imagination's), against the same transition of the data:

- the **data replay**: the task reward of the data's own rows, with the same context (both sides start it from the
  window's history by ``task.reset_context`` as the imagination does, draw the same commands from generators seeded
  alike and move on with their own contacts), so the two differ by the model's states and contacts only: the model's
  error in reward units, per term;
- the **recorded** reward, for a task whose reward reads no drawn context (``task.drawn_context_terms`` empty): for
  ANYmal the data's commands are not recorded, so that comparison would measure the drawn commands, not the model.

Steps are pooled in bands ending at the configured steps (``[1, 8, 32, 160]``: step 1, 2-8, 9-32, 33-160); steps past
the longest window the split holds are left out and named. Rewards are computed in float32 and a non-finite one
counts as 0, as the imagination's (:class:`mopo.imagination.env.ImaginationEnv`).
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import torch

from envs.tasks.task import Task
from mopo.diagnostics.paired_sums import PairedSums
from mopo.imagination.config import ImaginationConfig, check_compatible
from mopo.imagination.data import ImaginationData
from mopo.imagination.step import contacts_from_head
from worldmodel.base.errors import ConfigError
from worldmodel.data.windows import WindowData, chunked
from worldmodel.evaluation.evaluate import point_prediction, subset
from worldmodel.run.checkpoint import LoadedWorldModel
from worldmodel.truncation.rollout import autoregressive_rollout


class _Band:
    """The paired sums of one band of forecast steps."""

    def __init__(self) -> None:
        self.total, self.recorded, self.data_recorded = PairedSums(), PairedSums(), PairedSums()
        self.terms: dict[str, PairedSums] = {}


def replay_world_model(
    world_model: LoadedWorldModel,
    data: ImaginationData,
    task: Task,
    steps: list[int],
    split: str,
    max_windows: int,
    batch_size: int,
    seed: int,
) -> dict[str, Any]:
    """The reward of the model's open-loop predictions against the data's, per band (module docstring).

    Args:
        world_model: The loaded world model (on its device).
        data: Its dataset split (:func:`~mopo.evaluation.backends.load_imagination_data`).
        task: The task (its contact flags must be the model's contact head's).
        steps: Ascending last forecast steps of the bands.
        split: ``val`` (held-out segments) or ``train``.
        max_windows: Windows rolled out at most (a seeded subset).
        batch_size: Windows per rollout batch.
        seed: Seeds the window subset and the drawn context.

    Returns:
        ``run``, ``split``, ``history``, ``windows``, ``left_out_steps``, ``compared_with_recorded`` and ``bands``:
        each ``first_step``, ``last_step``, ``samples``, ``total`` (predicted against the data replay), ``terms``
        (name -> the same per term), ``total_vs_recorded`` and ``data_vs_recorded`` (None where not compared).

    Raises:
        ConfigError: If the model does not fit the task or the split has no window of ``history + 1`` rows.
    """
    check_compatible(ImaginationConfig(termination="task"), world_model, task)
    windows = data.val if split == "val" else data.train
    history = int(world_model.config["data"]["history"])
    kept = [step for step in steps if windows.long_horizon_starts(history, step).size > 0]
    if not kept:
        raise ConfigError(
            f"reward-replay: no {split} segment holds {history + steps[0]} rows (history {history} + "
            f"{steps[0]} forecast steps); lower steps or use longer segments"
        )
    horizon = kept[-1]
    starts = windows.long_horizon_starts(history, horizon)
    starts = starts[subset(len(starts), max_windows, seed)]
    bands = [_Band() for _ in kept]
    band_of_step = np.searchsorted(np.asarray(kept), np.arange(1, horizon + 1))  # step i -> its band
    with_recorded = not task.drawn_context_terms
    model = world_model.model
    was_training = model.training
    model.eval()
    for index, chunk in enumerate(chunked(starts, batch_size)):
        _replay_batch(world_model, windows, task, chunk, history, horizon, seed + index, bands, band_of_step)
    model.train(was_training)
    first_steps = [1, *(step + 1 for step in kept[:-1])]
    return {
        "run": str(world_model.path),
        "split": split,
        "history": history,
        "windows": len(starts),
        "left_out_steps": [step for step in steps if step not in kept],
        "compared_with_recorded": with_recorded,
        "bands": [
            {
                "first_step": first,
                "last_step": last,
                "samples": band.total.summary("predicted", "data")["samples"],
                "total": band.total.summary("predicted", "data"),
                "terms": {name: sums.summary("predicted", "data") for name, sums in band.terms.items()},
                "total_vs_recorded": band.recorded.summary("predicted", "recorded") if with_recorded else None,
                "data_vs_recorded": band.data_recorded.summary("data", "recorded") if with_recorded else None,
            }
            for first, last, band in zip(first_steps, kept, bands, strict=True)
        ],
    }


@torch.no_grad()
def _replay_batch(
    world_model: LoadedWorldModel,
    windows: WindowData,
    task: Task,
    starts: np.ndarray,
    history: int,
    horizon: int,
    seed: int,
    bands: list[_Band],
    band_of_step: np.ndarray,
) -> None:
    """One batch of windows (start rows ``starts`` (B,)): the model rolled out ``horizon`` steps, each step's reward
    added to its band."""
    dataset, device = windows.dataset, windows.device
    batch = windows.rows(starts, history + horizon)
    rows = starts[:, None] + np.arange(history + horizon)

    def raw(array: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(np.asarray(array[rows])).to(device, torch.float32)

    states, actions, rewards = raw(dataset.states), raw(dataset.actions), raw(dataset.rewards)
    contacts = None if dataset.contacts is None else raw(dataset.contacts)
    count = len(starts)
    generator = torch.Generator(device=device).manual_seed(seed)
    data_context = task.initial_context(count, device, generator)
    history_contacts = None if contacts is None else contacts[:, :history]
    task.reset_context(
        data_context, torch.arange(count, device=device), generator, actions[:, :history], history_contacts
    )
    model_context = copy.deepcopy(data_context)
    model_generator = torch.Generator(device=device).set_state(generator.get_state())
    previous = states[:, history - 1]  # the model side's state before the step: the real one at step 1

    def on_step(step: int, prediction: Any, target_row: int) -> None:
        nonlocal previous
        action, recorded = actions[:, target_row - 1], rewards[:, target_row - 1]
        predicted = windows.normalizer.denormalize_states(point_prediction(world_model.model, prediction))
        predicted_contacts = contacts_from_head(prediction) if contacts is not None else None
        model_reward, model_terms = task.reward(
            previous, action, predicted, context=model_context, contacts=predicted_contacts
        )
        data_contacts = None if contacts is None else contacts[:, target_row]
        data_reward, data_terms = task.reward(
            states[:, target_row - 1], action, states[:, target_row], context=data_context, contacts=data_contacts
        )
        band = bands[band_of_step[step - 1]]
        band.total.add(_finite(model_reward), data_reward)
        band.recorded.add(_finite(model_reward), recorded)
        band.data_recorded.add(data_reward, recorded)
        for name, value in model_terms.items():
            band.terms.setdefault(name, PairedSums()).add(_finite(value), data_terms[name])
        task.advance_context(model_context, action, predicted_contacts, model_generator)
        task.advance_context(data_context, action, data_contacts, generator)
        previous = predicted

    autoregressive_rollout(world_model.model, batch.states, batch.actions, history, horizon, on_step=on_step)


def _finite(values: torch.Tensor) -> torch.Tensor:
    """Non-finite rewards count as 0, as the imagination counts them."""
    return torch.nan_to_num(values, nan=0.0, posinf=0.0, neginf=0.0)
