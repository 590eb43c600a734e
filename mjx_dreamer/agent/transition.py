"""The row an agent acts on, stores and learns from (DreamerV3's replay convention)."""

from __future__ import annotations

from typing import NamedTuple

import jax

Array = jax.Array


class Transition(NamedTuple):
    """One replay row (DreamerV3 convention); leading dims vary by use ([N], [B, T], ...)."""

    obs: Array  # [..., O] f32
    image: Array  # [..., 64, 64, 3] uint8, or [..., 0] uint8 for featurized runs
    action: Array  # [..., A] f32 action chosen at obs (one-hot or unclipped real)
    reward: Array  # [...] f32 reward received on arriving at obs
    is_first: Array  # [...] bool
    is_last: Array  # [...] bool
    is_terminal: Array  # [...] bool
    context: Array  # [..., C] f32 *normalised* context
