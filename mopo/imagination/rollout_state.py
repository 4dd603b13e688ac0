"""The world model's own rollout state for N imagined envs: the GRU hidden state and the state(s) it is fed.

The imagination rolls the model out exactly as ``worldmodel/truncation/rollout.py`` does in training, validation and
calibration, so its per-step u is the same quantity (``mopo/imagination/penalty.py``):

- **member streams** (``model.feedback="per_head"`` on the shared GRU, or ``backbone="independent"``): every member
  is fed its own previous prediction (:meth:`WorldModel.feedback_state`), so the members' trajectories separate
  and their disagreement compounds. The fed states are (E, N, D), normalized. The hidden state is (layers, E x N,
  H) for the shared GRU (member-major: stream ``e * N + n``, the layout of :meth:`WorldModel.step`) and
  (E, layers, N, H) for independent GRUs. After a reset all E streams of an env start from the same warmed
  hidden state and the same last real state, as every rollout's first forecast step does.
- **one stream** (``feedback`` ``mean`` or ``random_head`` on the shared GRU): one state per env is fed, the
  state the policy observes; the hidden state is (layers, N, H).
"""

from __future__ import annotations

import torch
from torch import Tensor

from worldmodel.model.network import Prediction, WorldModel


class ModelRolloutState:
    """Hidden state and fed states of N envs (module docstring).

    Args:
        model: The world model (on ``device``).
        num_envs: N.
        device: Where the tensors live.
        compile_step: ``torch.compile`` the model's step (``ImaginationConfig.compile_step``); every step has the
            same shapes, so it compiles once.
    """

    def __init__(self, model: WorldModel, num_envs: int, device: torch.device, compile_step: bool = False) -> None:
        config = model.config
        self.model = model
        self._step = torch.compile(model.step, dynamic=False) if compile_step else model.step
        self.num_envs = num_envs
        self.num_members = model.num_members
        self.per_member = config.backbone == "independent" or config.feedback == "per_head"
        self._shared_streams = self.per_member and config.backbone == "shared"
        streams = num_envs * self.num_members if self._shared_streams else num_envs
        self.hidden = model.initial_hidden(streams, device)
        shape = (self.num_members, num_envs, model.state_dim) if self.per_member else (0,)
        self.fed = torch.zeros(shape, device=device)

    @property
    def kind(self) -> str:
        """``member_streams`` or ``one_stream`` (recorded in the imagination's description)."""
        return "member_streams" if self.per_member else "one_stream"

    def predict(self, observed: Tensor, action: Tensor) -> tuple[Prediction, Tensor]:
        """The members' prediction of the next state and the new hidden state (not yet committed).

        Args:
            observed: The normalized state the policy observes (N, D); fed only with one stream.
            action: Normalized action (N, A).
        """
        return self._step(self.hidden, self.fed if self.per_member else observed, action)

    def commit(self, hidden: Tensor, fed: Tensor | None) -> None:
        """Takes the step: the new hidden state and, with member streams, the fed states (E, N, D)."""
        self.hidden = hidden
        if self.per_member:
            assert fed is not None  # member streams always pass their fed states
            self.fed = fed

    def restart(self, env_ids: Tensor, states: Tensor, actions: Tensor) -> None:
        """Warms the GRU on the first ``history - 1`` pairs of K histories and scatters it into ``env_ids`` (K,).

        Args:
            env_ids: (K,) int64.
            states: Normalized history states (K, history, D); the last one is the state fed next.
            actions: Normalized history actions (K, history, A); the last one is not used.
        """
        _, hidden = self.model.encode(states[:, :-1], actions[:, :-1])
        if self._shared_streams:  # (layers, K, H) -> every member's stream of those envs
            layers, count, size = hidden.shape
            streams = self.hidden.view(layers, self.num_members, self.num_envs, size)
            copies = hidden.unsqueeze(1).expand(layers, self.num_members, count, size)
            self.hidden = streams.index_copy(2, env_ids, copies).view(layers, -1, size)
        else:
            self.hidden = self.hidden.index_copy(self.hidden.dim() - 2, env_ids, hidden)
        if self.per_member:
            last = states[:, -1].unsqueeze(0).expand(self.num_members, -1, -1)
            self.fed = self.fed.index_copy(1, env_ids, last)
