"""Replay ring buffer: shapes, wrap-around, windows never straddle the head."""

import jax
import jax.numpy as jnp
import numpy as np

from mjx_dreamer import replay as rb


def _row(n, value):
    return rb.Transition(
        obs=jnp.full((n, 3), value, jnp.float32),
        image=jnp.zeros((n, 0), jnp.uint8),
        action=jnp.zeros((n, 2)),
        reward=jnp.full((n,), value, jnp.float32) + jnp.arange(n) * 1000.0,
        is_first=jnp.zeros((n,), bool),
        is_last=jnp.zeros((n,), bool),
        is_terminal=jnp.zeros((n,), bool),
        context=jnp.zeros((n, 2)),
    )


def _fill(cap, n, rows):
    replay = rb.init(_row(n, 0.0), cap)
    add = jax.jit(rb.add)
    for i in range(rows):
        replay = add(replay, _row(n, float(i)))
    return replay


def test_shapes_and_first_flag():
    replay = _fill(20, 3, 10)
    batch = rb.sample(replay, jax.random.PRNGKey(0), 5, 4)
    assert batch.obs.shape == (5, 4, 3) and batch.reward.shape == (5, 4)
    assert bool(batch.is_first[:, 0].all()) and not bool(batch.is_first[:, 1:].any())


def test_windows_are_contiguous_and_never_straddle_the_head():
    cap, n, T = 10, 2, 4
    replay = _fill(cap, n, 23)  # wrapped twice; rows 13..22 are live
    assert int(replay.size) == cap and int(replay.pos) == 23 % cap
    batch = rb.sample(replay, jax.random.PRNGKey(1), 512, T)
    step = np.asarray(batch.reward) % 1000.0
    env = np.asarray(batch.reward) // 1000.0
    assert np.all(np.diff(step, axis=1) == 1.0)  # consecutive rows in time
    assert step.min() >= 13 and step.max() <= 22  # only live rows
    assert np.all(env == env[:, :1])  # one env per window
    assert set(np.unique(env)) == {0.0, 1.0}
    assert set(np.unique(step[:, 0])) == set(range(13, 23 - T + 1))  # all valid starts


def test_partially_filled_ring_samples_only_written_rows():
    replay = _fill(100, 1, 6)
    batch = rb.sample(replay, jax.random.PRNGKey(2), 256, 4)
    step = np.asarray(batch.reward)
    assert step.min() >= 0 and step.max() <= 5
    assert set(np.unique(step[:, 0])) == {0.0, 1.0, 2.0}
