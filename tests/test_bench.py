"""bench/ helpers that the benchmark tables rest on."""

import jax
import jax.numpy as jnp


def _conv(x, k):
    dims = ("NHWC", "HWIO", "NHWC")
    return jax.lax.conv_general_dilated(x, k, (2, 2), "SAME", dimension_numbers=dims)


def test_module_flops_counts_scan_trips_convolutions_and_not_dilation_zeros():
    """bench/xla_profile.module_flops on an optimized module: a dot inside a 5-step
    scan counts 5 times, a strided convolution 2 x outputs x kernel taps x inputs, and
    its input gradient (a convolution over an input dilated by the stride) as many
    multiply-adds as the forward, not the 4x that the inserted zeros would add."""
    from bench.xla_profile import module_flops

    x, k = jnp.ones((2, 8, 8, 3)), jnp.ones((4, 4, 3, 4))
    h, w = jnp.ones((8, 32)), jnp.ones((32, 32))

    def forward(x, k, h, w):
        step = lambda c, _: (jnp.tanh(c @ w), None)
        return _conv(x, k).sum() + jax.lax.scan(step, h, None, length=5)[0].sum()

    input_grad = jax.grad(lambda x, k: (_conv(x, k) ** 2).sum())
    conv = 2 * (2 * 4 * 4 * 4) * (4 * 4 * 3)  # [2, 4, 4, 4] outputs, 48 taps each
    dots = 5 * 2 * 8 * 32 * 32
    for fn, args, want in (
        (forward, (x, k, h, w), conv + dots),
        (input_grad, (x, k), 2 * conv),
    ):
        assert module_flops(jax.jit(fn).lower(*args).compile().as_text()) == want


def test_hlo_index_gives_a_convolution_its_flops(tmp_path):
    """bench/xla_profile.hlo_index, which names the kernels of a trace, gives the
    instruction that holds a convolution (itself or its fusion) the convolution's
    FLOPs, and a dot its 2 M N K, as module_flops counts them."""
    from bench.xla_profile import hlo_index

    x, k = jnp.ones((2, 8, 8, 3)), jnp.ones((4, 4, 3, 4))
    h, w = jnp.ones((8, 32)), jnp.ones((32, 16))
    fn = lambda x, k, h, w: _conv(x, k).sum() + jnp.tanh(h @ w).sum()
    text = jax.jit(fn).lower(x, k, h, w).compile().as_text()
    (tmp_path / "m.after_optimizations.txt").write_text(text)
    flops = {f for _, _, f in hlo_index(str(tmp_path)).values() if f}
    assert flops == {2 * (2 * 4 * 4 * 4) * (4 * 4 * 3), 2 * 8 * 32 * 16}


def test_repro_counts_the_episodes_whose_returns_differ_in_any_bit():
    """bench/repro.compare: bit-identical only when every return matches exactly; a
    last-bit difference counts as a differing episode."""
    import numpy as np

    from bench.repro import compare

    a = [1.0, 2.0, 3.0]
    b = [1.0, float(np.nextafter(np.float32(2.0), np.float32(3.0))), 3.5]
    same, other = compare(a, list(a)), compare(a, b)
    assert same["identical"] and same["episodes_differing"] == 0
    assert not other["identical"] and other["episodes_differing"] == 2
    assert other["max_abs_diff"] == 0.5
