"""Test-session settings shared by every test package."""

from __future__ import annotations

import torch

# Tiny models run fastest on one thread, and two intra-op threads on a 2-core machine that is doing
# anything else slow small matmuls down by an order of magnitude.
torch.set_num_threads(1)
