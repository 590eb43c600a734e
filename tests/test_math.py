"""Math of the agent against small numpy references (eager, no big jits)."""

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from mjx_dreamer.agent import dists
from mjx_dreamer.agent.behavior import (
    lambda_return,
    retnorm_scale,
    retnorm_update,
    return_weights,
    split_grad,
)
from mjx_dreamer.agent.dreamer import slow_critic_ema
from mjx_dreamer.agent.nets import ImageDecoder, Upsample, symexp, symlog
from mjx_dreamer.agent.world_model import kl_losses, reconstruction_losses


def test_symlog_symexp_inverse():
    x = jnp.array([-1e4, -50.0, -1.0, -1e-3, 0.0, 1e-3, 0.5, 1.0, 50.0, 1e4])
    np.testing.assert_allclose(symexp(symlog(x)), x, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(symlog(x), np.sign(x) * np.log1p(np.abs(x)), rtol=1e-6)


def _twohot_np(y: float, bins: np.ndarray) -> np.ndarray:
    """Reference twohot of one value in symlog space."""
    w = np.zeros(len(bins))
    if y <= bins[0]:
        w[0] = 1.0
    elif y >= bins[-1]:
        w[-1] = 1.0
    else:
        k = np.searchsorted(bins, y, side="right") - 1
        w[k] = (bins[k + 1] - y) / (bins[k + 1] - bins[k])
        w[k + 1] = (y - bins[k]) / (bins[k + 1] - bins[k])
    return w


def test_twohot_roundtrip_and_loss():
    bins = dists.twohot_bins(255)
    assert bins.shape == (255,) and float(bins[0]) == -20.0 and float(bins[-1]) == 20.0
    raw = np.array(
        [-1e9, -300.0, -3.0, -0.2, 0.0, 0.1, 0.157, 7.0, 1e3, 1e9], np.float32
    )
    w = np.asarray(dists.twohot_encode(symlog(jnp.asarray(raw)), bins))
    np_bins = np.asarray(bins, np.float64)
    ref = np.stack([_twohot_np(float(np.asarray(symlog(r))), np_bins) for r in raw])
    np.testing.assert_allclose(w, ref, atol=1e-5)
    np.testing.assert_allclose(w.sum(-1), 1.0, rtol=1e-6)
    assert ((w > 0).sum(-1) <= 2).all()
    # Decode: the expectation in symlog space recovers in-range targets exactly.
    inside = np.abs(np.asarray(symlog(jnp.asarray(raw)))) < 20
    logits = jnp.log(jnp.asarray(w) + 1e-30)
    mean = np.asarray(dists.twohot_mean(logits, bins))
    np.testing.assert_allclose(mean[inside], raw[inside], rtol=1e-4, atol=1e-5)
    # Loss against a numpy log-softmax cross-entropy.
    logits = jax.random.normal(jax.random.PRNGKey(0), (len(raw), 255))
    lp = np.asarray(jax.nn.log_softmax(logits, -1), np.float64)
    ref_loss = -(ref * lp).sum(-1)
    loss = -dists.twohot_log_prob(logits, jnp.asarray(raw), bins)
    np.testing.assert_allclose(loss, ref_loss, rtol=1e-5)


def test_twohot_log_prob_gather_equals_dense_encoding():
    # The loss gathers two bins; check it against the dense twohot at bin edges too.
    bins = dists.twohot_bins(255)
    rng = np.random.default_rng(1)
    y = np.concatenate([np.asarray(bins), rng.normal(0, 8, 500), [-25.0, 25.0]])
    raw = np.asarray(symexp(jnp.asarray(y, jnp.float32)))
    logits = jax.random.normal(jax.random.PRNGKey(2), (len(raw), 255))
    dense = lambda lg: (
        dists.twohot_encode(symlog(jnp.asarray(raw)), bins) * jax.nn.log_softmax(lg)
    ).sum(-1)
    fast = lambda lg: dists.twohot_log_prob(lg, jnp.asarray(raw), bins)
    np.testing.assert_allclose(fast(logits), dense(logits), rtol=1e-5, atol=1e-5)
    g_fast = jax.grad(lambda lg: fast(lg).sum())(logits)
    g_dense = jax.grad(lambda lg: dense(lg).sum())(logits)
    np.testing.assert_allclose(g_fast, g_dense, atol=1e-6)


def test_lambda_return_matches_loop():
    H, M, gamma, lam = 6, 3, 0.99, 0.95
    rng = np.random.default_rng(0)
    r, v = rng.normal(size=(H + 1, M)), rng.normal(size=(H + 1, M))
    n = (rng.random((H + 1, M)) > 0.2).astype(np.float64)
    ref = np.zeros((H + 1, M))
    ref[H] = v[H]
    for k in reversed(range(H)):
        ref[k] = r[k + 1] + gamma * n[k + 1] * ((1 - lam) * v[k + 1] + lam * ref[k + 1])
    f32 = lambda a: jnp.asarray(a, jnp.float32)
    ret = lambda_return(f32(r), f32(n), f32(v), gamma, lam)
    assert ret.shape == (H, M)
    np.testing.assert_allclose(ret, ref[:H], rtol=1e-5, atol=1e-5)
    w = return_weights(f32(n), gamma)
    np.testing.assert_allclose(w, np.cumprod(gamma * n, 0) / gamma, rtol=1e-5)
    np.testing.assert_allclose(w[0], n[0])


def test_percentile_retnorm():
    ret = jnp.asarray(np.random.default_rng(1).normal(3.0, 10.0, (15, 64)), jnp.float32)
    p5, p95 = np.percentile(np.asarray(ret), 5), np.percentile(np.asarray(ret), 95)
    zero = jnp.zeros(())
    lo, hi = retnorm_update(zero, zero, ret, 0.99, 5.0, 95.0)
    # From 0 with no bias correction: one step moves only 1% of the way.
    np.testing.assert_allclose([lo, hi], [0.01 * p5, 0.01 * p95], rtol=1e-5)
    lo2, hi2 = retnorm_update(lo, hi, ret, 0.99, 5.0, 95.0)
    np.testing.assert_allclose(lo2, 0.99 * 0.01 * p5 + 0.01 * p5, rtol=1e-5)
    np.testing.assert_allclose(hi2, 0.99 * 0.01 * p95 + 0.01 * p95, rtol=1e-5)
    assert float(retnorm_scale(lo, hi, 1.0)) == 1.0  # the span is still below the floor
    np.testing.assert_allclose(
        retnorm_scale(jnp.asarray(-2.0), jnp.asarray(5.0), 1.0), 7
    )


def test_onehot_sample_frequencies_match_the_probabilities():
    # Two distributions, one with a near-zero class (unimix floor) and one peaked.
    logits = dists.unimix(
        jnp.array([[0.0, 1.0, 2.0, -40.0], [5.0, 0.0, 0.0, 0.0]]), 0.01
    )
    n = 100_000
    keys = jax.random.split(jax.random.PRNGKey(7), n)
    samples = jax.vmap(lambda k: dists.onehot_sample(k, logits))(keys)
    assert samples.shape == (n, 2, 4)
    np.testing.assert_array_equal(samples.sum(-1), 1.0)
    freq = np.asarray(samples.mean(0))
    probs = np.asarray(jnp.exp(logits))
    # 5 binomial standard errors, plus a small floor for the tiny class.
    tol = 5 * np.sqrt(probs * (1 - probs) / n) + 1e-4
    assert np.all(np.abs(freq - probs) < tol), (freq, probs)


def test_straight_through_forward_and_gradient():
    logits = jax.random.normal(jax.random.PRNGKey(2), (5, 4, 6))
    key = jax.random.PRNGKey(3)
    sample = dists.onehot_st_sample(key, logits)
    np.testing.assert_allclose(sample, dists.onehot_sample(key, logits), atol=1e-6)
    np.testing.assert_allclose(sample.sum(-1), 1.0, atol=1e-6)
    assert set(np.round(np.asarray(sample), 5).ravel()) <= {0.0, 1.0}
    c = jax.random.normal(jax.random.PRNGKey(4), logits.shape)
    g_st = jax.grad(lambda lg: (c * dists.onehot_st_sample(key, lg)).sum())(logits)
    g_p = jax.grad(lambda lg: (c * jax.nn.softmax(lg, -1)).sum())(logits)
    np.testing.assert_allclose(g_st, g_p, rtol=1e-5, atol=1e-7)


def test_unimix():
    logits = jnp.array([[50.0, -50.0, 0.0, 0.0]])
    mixed = dists.unimix(logits, 0.01)
    probs = np.asarray(jnp.exp(mixed))
    ref = 0.99 * np.asarray(jax.nn.softmax(logits, -1)) + 0.01 / 4
    np.testing.assert_allclose(probs, ref, rtol=1e-5)
    assert probs.min() >= 0.01 / 4 * 0.999
    np.testing.assert_allclose(probs.sum(-1), 1.0, rtol=1e-6)


def test_kl_summed_over_latents_and_free_bits():
    k1, k2 = jax.random.split(jax.random.PRNGKey(5))
    lhs = jax.random.normal(k1, (3, 8, 8))
    rhs = jax.random.normal(k2, (3, 8, 8))
    p, q = np.asarray(jax.nn.softmax(lhs, -1)), np.asarray(jax.nn.softmax(rhs, -1))
    ref = (p * (np.log(p) - np.log(q))).sum((-2, -1))
    np.testing.assert_allclose(dists.cat_kl(lhs, rhs), ref, rtol=1e-5)
    np.testing.assert_allclose(dists.cat_kl(lhs, lhs), 0.0, atol=1e-6)
    # Free bits: below 1 nat (summed over latents) the loss is flat, above it is the KL.
    close = lhs + 0.01 * rhs
    free = lambda r: jnp.maximum(1.0, dists.cat_kl(lhs, r)).sum()
    assert float(dists.cat_kl(lhs, close).max()) < 1.0
    np.testing.assert_allclose(jax.grad(free)(close), 0.0)
    assert float(jnp.abs(jax.grad(free)(rhs)).max()) > 0


def test_kl_balancing_routes_gradients_and_clips_at_free_bits():
    k1, k2 = jax.random.split(jax.random.PRNGKey(6))
    post, prior = jax.random.normal(k1, (4, 8, 8)), jax.random.normal(k2, (4, 8, 8))
    out = kl_losses(post, prior, 1.0)
    np.testing.assert_allclose(out["dyn"], jnp.maximum(1.0, dists.cat_kl(post, prior)))
    np.testing.assert_allclose(out["rep"], out["dyn"])  # same value, other gradient
    # dyn trains only the prior, rep only the posterior.
    dyn = jax.grad(lambda a, b: kl_losses(a, b, 1.0)["dyn"].sum(), (0, 1))(post, prior)
    rep = jax.grad(lambda a, b: kl_losses(a, b, 1.0)["rep"].sum(), (0, 1))(post, prior)
    assert float(jnp.abs(dyn[0]).max()) == 0 and float(jnp.abs(dyn[1]).max()) > 0
    assert float(jnp.abs(rep[1]).max()) == 0 and float(jnp.abs(rep[0]).max()) > 0
    # Far above the clip everywhere: a huge free-bits value flattens both.
    flat = kl_losses(post, prior, 1e6)
    np.testing.assert_allclose(flat["dyn"], 1e6)


def test_reconstruction_losses_pick_the_loss_per_key():
    pred, target = jnp.full((2, 3, 4), 0.5), jnp.full((2, 3, 4), 3.0)
    img_pred = jnp.full((2, 3, 8, 8, 3), 0.5)
    img = jnp.full((2, 3, 8, 8, 3), 255, jnp.uint8)
    out = reconstruction_losses(
        {"obs": pred, "image": img_pred}, {"obs": target, "image": img}
    )
    # Vectors: the prediction lives in symlog space; squared error summed over features.
    ref = ((0.5 - np.log1p(3.0)) ** 2) * 4
    np.testing.assert_allclose(out["obs"], ref, rtol=1e-6)
    # Pixels: plain squared error against image / 255, summed: (0.5 - 1)^2 * 8 * 8 * 3.
    np.testing.assert_allclose(out["image"], 48.0)


def test_slow_critic_copies_first_then_moves_two_percent():
    critic, slow = {"w": jnp.full(3, 1.0)}, {"w": jnp.full(3, 0.0)}
    first = slow_critic_ema(critic, slow, jnp.asarray(0), 0.02)
    np.testing.assert_allclose(first["w"], 1.0)
    later = slow_critic_ema(critic, slow, jnp.asarray(5), 0.02)
    np.testing.assert_allclose(later["w"], 0.02, rtol=1e-6)


def test_actor_distributions():
    raw = jnp.array([[-30.0, -0.3, 0.0, 0.4, 30.0, 2.0, -5.0, 0.0]])  # A = 4
    d = dists.normal_dist(raw, 0.1, 1.0)
    assert float(d.std.min()) >= 0.1 and float(d.std.max()) <= 1.0
    np.testing.assert_allclose(d.mean, np.tanh(raw[:, :4]), rtol=1e-6)
    np.testing.assert_allclose(
        d.std, 0.9 / (1 + np.exp(-(raw[:, 4:] + 2))) + 0.1, rtol=1e-5
    )
    ent = 0.5 * np.log(2 * np.pi * np.e * np.asarray(d.std) ** 2)
    np.testing.assert_allclose(dists.action_entropy(d), ent.sum(-1), rtol=1e-5)
    a = dists.action_sample(d, jax.random.PRNGKey(0))
    lp = -0.5 * ((a - d.mean) / d.std) ** 2 - np.log(np.sqrt(2 * np.pi) * d.std)
    np.testing.assert_allclose(dists.action_log_prob(d, a), lp.sum(-1), rtol=1e-5)
    disc = dists.discrete_dist(raw[:, :4], 0.01)
    np.testing.assert_allclose(jnp.exp(disc.logits).min(), 0.01 / 4, rtol=1e-3)
    np.testing.assert_allclose(dists.action_mode(disc), [[0, 0, 0, 1]])
    bern = dists.bernoulli_log_prob(jnp.array([0.3, -2.0]), jnp.array([1.0, 0.0]))
    np.testing.assert_allclose(
        bern, np.log([1 / (1 + np.exp(-0.3)), 1 / (1 + np.exp(-2))])
    )


def test_split_grad_routes_each_output_to_one_argument():
    # y = p * x once; y_x takes the gradient to x only, y_p to p only.
    f = lambda p, x: p * x
    p, x = jnp.array([2.0, 3.0]), jnp.array([5.0, 7.0])

    def loss(p, x):
        y_x, y_p = split_grad(f, p, x)
        return (y_x**2).sum() + 10.0 * y_p.sum()

    gp, gx = jax.grad(loss, (0, 1))(p, x)
    np.testing.assert_allclose(gp, 10.0 * x)  # from y_p only
    np.testing.assert_allclose(gx, 2.0 * p * x * p)  # from y_x only
    y_x, y_p = split_grad(f, p, x)
    np.testing.assert_array_equal(y_x, p * x)
    np.testing.assert_array_equal(y_p, p * x)


def test_upsample_equals_conv_transpose():
    """The 2x2-conv + depth-to-space layer is flax's ConvTranspose(k4, s2, SAME) exactly."""
    key = jax.random.PRNGKey(6)
    x = jax.random.normal(key, (2, 4, 4, 3))
    ct = nn.ConvTranspose(5, (4, 4), strides=(2, 2), padding="SAME", use_bias=False)
    W = np.asarray(ct.init(key, x)["params"]["kernel"])[::-1, ::-1]  # [4, 4, 3, 5]
    K = np.zeros((2, 2, 3, 4, 5), np.float32)
    for py, px, dy, dx in np.ndindex(2, 2, 2, 2):
        # Phase (py, px) at window tap (dy, dx) reads kernel tap (1 + 2 - py - 2 dy, ...).
        K[dy, dx, :, 2 * py + px] = W[3 - py - 2 * dy, 3 - px - 2 * dx]
    params = {"Conv_0": {"kernel": jnp.asarray(K.reshape(2, 2, 3, 20))}}
    y = Upsample(5).apply({"params": params}, x)
    np.testing.assert_allclose(
        y, ct.apply({"params": {"kernel": W[::-1, ::-1]}}, x), atol=1e-5
    )
    dec = ImageDecoder(depth=2)
    out, _ = jax.eval_shape(dec.init_with_output, key, jnp.zeros((3, 7, 10)))
    assert out.shape == (3, 7, 64, 64, 3)
