"""Replay ring buffer: shapes, wrap-around, windows never straddle the head."""

import jax
import jax.numpy as jnp
import numpy as np

from mjx_dreamer.loop import replay as rb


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


def _batched(replay):
    """Host form with a leading agent axis of 2 (as checkpoints store it)."""
    return jax.tree.map(lambda x: np.stack([np.asarray(x)] * 2), replay)


def _assert_same(a, b):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(x, y)


def test_trim_keeps_only_written_rows_and_untrim_restores_bit_exactly():
    part = _batched(_fill(cap=50, n=3, rows=7))
    small = rb.trim(part)
    assert small.data.obs.shape == (2, 7, 3, 3)
    _assert_same(rb.untrim(small, 50), part)
    full = _batched(_fill(cap=5, n=3, rows=7))  # wrapped: nothing to drop
    assert rb.trim(full).data.obs.shape == (2, 5, 3, 3)
    _assert_same(rb.untrim(rb.trim(full), 5), full)


def test_untrim_into_a_larger_ring_keeps_time_order():
    # A full ring of 5 (rows 2..6, head at 2) grown to 8 holds what a ring of 8 that
    # saw only rows 2..6 holds, so an extended run samples the same history.
    grown = rb.untrim(rb.trim(_batched(_fill(cap=5, n=3, rows=7))), 8)
    ref = rb.init(_row(3, 0.0), 8)
    for i in range(2, 7):
        ref = rb.add(ref, _row(3, float(i)))
    _assert_same(grown, _batched(ref))
