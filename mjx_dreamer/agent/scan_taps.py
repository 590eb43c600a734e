"""The observe scan with the weight gradients of its layers taken once, after the scan.

Reverse-mode autodiff of a scan adds every step's weight gradient x_t^T dy_t into an
accumulator carried through the backward loop: for the observe scan (T = 64 steps of
B = 16 rows) that is a read and write of each kernel per step (the GRU's is 6 MB).
Here the scanned layers multiply stop_gradient(kernel) and add a zero "tap" input
per step; the backward scan then returns dy_t as the taps' cotangent, and each
kernel's gradient is one product over all T B rows, sum_t x_t^T dy_t, after the scan
(docs/method.md, section 4.2). Same math; the sum is in another order.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp

from mjx_dreamer.agent.nets import OneHotDense, onehot_dense

Array = jax.Array
sg = jax.lax.stop_gradient


class Tap(NamedTuple):
    """One tapped product y = x K[:rows] inside the scanned step.

    The module's method computes exactly that product (a Dense's or OneHotDense's
    __call__, or a method of the scanned module that returns x K[:rows] in float32).
    """

    module: tuple[str, ...]  # path of the module whose method computes it
    method: str  # that method
    kernel: tuple[str, ...]  # path of the kernel in the RSSM's params
    rows: int | None  # the product uses kernel[:rows] (None: all rows)
    units: int  # columns of y


def _product(ctx, tap: Tap, params: Any, x: Array) -> Array:
    """The tapped module's output with a stopped kernel -> y [..., units]."""
    kernel = sg(_get(params, tap.kernel))
    kernel = kernel if tap.rows is None else kernel[: tap.rows]
    mod = ctx.module
    d = mod.dtype or jnp.float32
    if isinstance(mod, nn.Dense):  # as flax's Dense computes it
        y = jnp.dot(x.astype(d), kernel.astype(d))
        if mod.use_bias:  # the bias keeps its gradient: [units] per step is cheap
            y = y + mod.variables["params"]["bias"].astype(d)
        return y
    if isinstance(mod, OneHotDense):
        return onehot_dense(x, kernel, mod.block, d)
    # A method of the module itself: a product in its dtype, summed in float32.
    return jnp.dot(x.astype(d), kernel.astype(d), preferred_element_type=jnp.float32)


def _get(tree: Any, path: tuple[str, ...]) -> Any:
    for p in path:
        tree = tree[p]
    return tree


def _interceptor(taps: dict[str, Tap], params: Any, tap_in: dict, record: dict):
    """flax method interceptor: tapped products use sg(kernel) + tap and record x."""
    where = {(t.module, t.method): name for name, t in taps.items()}

    def intercept(next_fun, args, kwargs, ctx):
        name = where.get((tuple(ctx.module.path), ctx.method_name))
        if name is None or kwargs:
            return next_fun(*args, **kwargs)
        (x,) = args
        assert name not in record, f"tapped product {name} called twice in a step"
        record[name] = x
        y = _product(ctx, taps[name], params, x)
        return y + tap_in[name].astype(y.dtype)

    return intercept


def scan(
    step: Callable[[Any, Any, Any], Any],
    taps: dict[str, Tap],
    params: Any,
    init: Any,
    xs: Any,
    unroll: int = 1,
) -> Any:
    """ys of scan(lambda c, x: (y := step(params, c, x), y), init, xs) [T, ...].

    step(params, carry, x) -> the next carry, which is also the step's output (the
    observe scan's posterior). Under reverse-mode autodiff, the tapped kernels'
    gradients are taken once after the scan (module docstring).
    """
    if not taps:
        return _plain(step, params, init, xs, unroll)
    return _scan(step, _freeze(taps), unroll, params, init, xs)


def _freeze(taps: dict[str, Tap]) -> tuple[tuple[str, Tap], ...]:
    return tuple(sorted(taps.items()))


def _plain(step, params, init, xs, unroll):
    def body(carry, x):
        carry = step(params, carry, x)
        return carry, carry

    return jax.lax.scan(body, init, xs, unroll=unroll)[1]


def _tapped(step, taps, params, init, xs, tap_xs, unroll):
    """The scan with taps -> (ys, recorded inputs {name: [T, ..., in]})."""

    def body(carry, x):
        x, tap_in = x
        record: dict = {}
        with nn.intercept_methods(_interceptor(taps, params, tap_in, record)):
            carry = step(params, carry, x)
        missing = set(taps) - set(record)
        assert not missing, f"tapped products not called: {sorted(missing)}"
        return carry, (carry, record)

    _, (ys, record) = jax.lax.scan(body, init, (xs, tap_xs), unroll=unroll)
    return ys, record


@functools.partial(jax.custom_vjp, nondiff_argnums=(0, 1, 2))
def _scan(step, taps, unroll, params, init, xs):
    return _plain(step, params, init, xs, unroll)


def _scan_fwd(step, taps, unroll, params, init, xs):
    taps = dict(taps)
    T = jax.tree.leaves(xs)[0].shape[0]
    rows = jax.tree.leaves(init)[0].shape[:-1]
    tap_xs = {n: jnp.zeros((T, *rows, t.units), jnp.float32) for n, t in taps.items()}
    f = lambda p, c, x, tx: _tapped(step, taps, p, c, x, tx, unroll)
    ys, vjp, record = jax.vjp(f, params, init, xs, tap_xs, has_aux=True)
    return ys, (vjp, record)


def _scan_bwd(step, taps, unroll, res, ct):
    vjp, record = res
    ct_params, ct_init, ct_xs, ct_taps = vjp(ct)
    for name, tap in taps:
        x, dy = record[name], ct_taps[name]
        grad = jnp.einsum("...i,...o->io", x.astype(jnp.float32), dy)
        ct_params = _add_rows(ct_params, tap.kernel, grad)
    return ct_params, ct_init, ct_xs


def _add_rows(tree: Any, path: tuple[str, ...], grad: Array) -> Any:
    """tree with grad [R, U] added to the first R rows of the leaf at path."""
    if not path:
        if grad.shape[0] == tree.shape[0]:
            return tree + grad.astype(tree.dtype)
        return tree.at[: grad.shape[0]].add(grad.astype(tree.dtype))
    head, *rest = path
    out = dict(tree)
    out[head] = _add_rows(tree[head], tuple(rest), grad)
    return type(tree)(out)


_scan.defvjp(_scan_fwd, _scan_bwd)
