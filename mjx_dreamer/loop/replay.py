"""On-device replay: a per-env ring buffer of rows, sampled as windows of T steps."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from mjx_dreamer.agent.transition import Transition

Array = jax.Array


@struct.dataclass
class Replay:
    """Time-major ring of rows for N lockstep envs: leaves [cap, N, ...]."""

    data: Transition  # leaves [cap, N, ...]
    pos: Array  # [] i32 next row to write
    size: Array  # [] i32 rows written so far (<= cap)


def init(row: Transition, capacity: int) -> Replay:
    """Empty ring of `capacity` rows shaped like `row` (leaves [N, ...])."""
    data = jax.tree.map(lambda x: jnp.zeros((capacity, *x.shape), x.dtype), row)
    zero = jnp.zeros((), jnp.int32)
    return Replay(data=data, pos=zero, size=zero)


def add(replay: Replay, row: Transition) -> Replay:
    """Write one row per env (leaves [N, ...]) at the head; the oldest row is evicted."""
    cap = jax.tree.leaves(replay.data)[0].shape[0]
    data = jax.tree.map(lambda buf, x: buf.at[replay.pos].set(x), replay.data, row)
    return replay.replace(
        data=data, pos=(replay.pos + 1) % cap, size=jnp.minimum(replay.size + 1, cap)
    )


def sample(replay: Replay, key: Array, batch: int, length: int) -> Transition:
    """Uniform windows over (env, start) that are fully written -> leaves [B, T, ...]."""
    cap, num_envs = jax.tree.leaves(replay.data)[0].shape[:2]
    k_env, k_start = jax.random.split(key)
    env = jax.random.randint(k_env, (batch,), 0, num_envs)
    # Starts are counted from the oldest row, so a window never straddles the head.
    oldest = (replay.pos - replay.size) % cap
    offset = jax.random.randint(k_start, (batch,), 0, replay.size - length + 1)
    rows = (oldest + offset[:, None] + jnp.arange(length)[None, :]) % cap  # [B, T]
    out = jax.tree.map(lambda buf: buf[rows, env[:, None]], replay.data)
    # DreamerV3 forces the first row of every window to start a sequence.
    return out._replace(is_first=out.is_first.at[:, 0].set(True))


# --- checkpoint form (host numpy, a leading agent axis: leaves [G, cap, N, ...]) -------


def filled_rows(replay: Replay) -> int:
    """Rows any agent has written: the rest of the ring is still all zeros."""
    return int(np.max(np.asarray(replay.size)))


def trim(replay: Replay) -> Replay:
    """Drop the never-written tail of the ring (a checkpoint early in a run is small)."""
    rows = filled_rows(replay)
    return replay.replace(data=jax.tree.map(lambda x: x[:, :rows], replay.data))


def untrim(replay: Replay, capacity: int) -> Replay:
    """Inverse of `trim` into a ring of `capacity` rows (more if the run was extended).

    Same capacity: zero rows are appended back, bit-identical to the saved ring. A
    larger one (train.steps grew on resume): rows are put in time order, head after.
    """
    rows = jax.tree.leaves(replay.data)[0].shape[1]
    if capacity < rows:
        raise ValueError(f"replay of {rows} rows does not fit {capacity}")
    pos, size = np.asarray(replay.pos), np.asarray(replay.size)
    if capacity > rows > 0:  # the oldest row (at pos in a full ring) becomes row 0
        start = (pos - size) % rows
        order = (start[:, None] + np.arange(rows)[None]) % rows  # [G, rows]
        take = lambda x: np.take_along_axis(
            x, order.reshape(order.shape + (1,) * (x.ndim - 2)), axis=1
        )
        replay = replay.replace(data=jax.tree.map(take, replay.data), pos=size.copy())

    def pad(x):
        return np.concatenate(
            [x, np.zeros((x.shape[0], capacity - rows, *x.shape[2:]), x.dtype)], 1
        )

    return replay.replace(data=jax.tree.map(pad, replay.data))
