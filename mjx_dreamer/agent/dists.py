"""Distributions as pure functions: unimix one-hot, twohot, symlog-MSE, Bernoulli, actor.

Everything here computes in float32 (docs/method.md 3.2-3.4, 5.4).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mjx_dreamer.agent.nets import symexp, symlog

Array = jax.Array
sg = jax.lax.stop_gradient
HIGHEST = jax.lax.Precision.HIGHEST


# --- categorical (latents and discrete actions) -------------------------------------


def unimix(logits: Array, mix: float) -> Array:
    """[..., K] logits -> log(mix/K + (1-mix) softmax): 1% uniform keeps probs > 0."""
    if mix == 0.0:
        return jax.nn.log_softmax(logits.astype(jnp.float32), -1)
    probs = jax.nn.softmax(logits.astype(jnp.float32), -1)
    probs = (1.0 - mix) * probs + mix / logits.shape[-1]
    return jnp.log(probs)


def onehot_sample(key: Array, logits: Array) -> Array:
    """[..., K] logits -> an exact one-hot sample [..., K] (no gradient).

    Inverse CDF with one uniform per distribution, not Gumbel-max's K: the latents are
    32 x 32 over every imagined step, and K random numbers and two logs per class cost
    several times this on a CPU (docs/benchmarks.md 2.4).
    """
    k = logits.shape[-1]
    # The cumulative sum and the count below as products with constant [K, K] / [K]
    # matrices: XLA's CPU cumsum (a reduce-window) and a 32-wide reduction were several
    # times slower than these small matmuls (docs/benchmarks.md, section 9.4).
    probs = jax.nn.softmax(sg(logits).astype(jnp.float32), -1)
    cdf = jnp.dot(probs, np.triu(np.ones((k, k), np.float32)), precision=HIGHEST)
    u = jax.random.uniform(key, logits.shape[:-1] + (1,)) * cdf[..., -1:]
    below = (cdf <= u).astype(jnp.float32)
    count = jnp.dot(below, np.ones(k, np.float32), precision=HIGHEST)
    # The min guards the rounding at u ~ 1.
    idx = jnp.minimum(count.astype(jnp.int32), k - 1)
    return jax.nn.one_hot(idx, k, dtype=jnp.float32)


def straight_through(sample: Array, logits: Array) -> Array:
    """sg(s) + p - sg(p): forward value s, gradient of the probabilities p."""
    probs = jax.nn.softmax(logits, -1)
    return sg(sample) + probs - sg(probs)


def onehot_st_sample(key: Array, logits: Array) -> Array:
    """[..., K] logits -> straight-through one-hot sample [..., K]."""
    return straight_through(onehot_sample(key, logits), logits)


def onehot_mode(logits: Array) -> Array:
    """[..., K] logits -> one-hot argmax [..., K]."""
    return jax.nn.one_hot(jnp.argmax(logits, -1), logits.shape[-1], dtype=jnp.float32)


def cat_kl(lhs: Array, rhs: Array) -> Array:
    """KL[lhs || rhs] of [..., S, K] logits, summed over the S latents -> [...]."""
    lp, rp = jax.nn.log_softmax(lhs, -1), jax.nn.log_softmax(rhs, -1)
    return (jnp.exp(lp) * (lp - rp)).sum((-2, -1))


def cat_entropy(logits: Array) -> Array:
    """Entropy of [..., K] logits -> [...]."""
    logp = jax.nn.log_softmax(logits, -1)
    return -(jnp.exp(logp) * logp).sum(-1)


def cat_log_prob(logits: Array, onehot: Array) -> Array:
    """log p(onehot) of [..., K] logits -> [...]."""
    return (onehot * jax.nn.log_softmax(logits, -1)).sum(-1)


# --- twohot regression (reward, critic) ---------------------------------------------


def twohot_bins(n: int = 255, low: float = -20.0, high: float = 20.0) -> Array:
    """Bin positions [n] in symlog space."""
    return jnp.linspace(low, high, n, dtype=jnp.float32)


def twohot_encode(y: Array, bins: Array) -> Array:
    """[...] values already in symlog space -> [..., n] twohot weights (end bins clip)."""
    n = bins.shape[0]
    y = y[..., None]
    below = jnp.clip((bins <= y).sum(-1) - 1, 0, n - 1)
    above = jnp.clip(n - (bins > y).sum(-1), 0, n - 1)
    y = y[..., 0]
    equal = below == above
    d_below = jnp.where(equal, 1.0, jnp.abs(bins[below] - y))
    d_above = jnp.where(equal, 1.0, jnp.abs(bins[above] - y))
    total = d_below + d_above
    return (
        jax.nn.one_hot(below, n) * (d_above / total)[..., None]
        + jax.nn.one_hot(above, n) * (d_below / total)[..., None]
    )


def _twohot_pair(y: Array, bins: Array) -> tuple[Array, Array, Array, Array]:
    """Symlog values [...] -> (below, above) bin indices and their twohot weights."""
    n = bins.shape[0]
    step = (bins[-1] - bins[0]) / (n - 1)
    i = jnp.clip(jnp.floor((y - bins[0]) / step).astype(jnp.int32), 0, n - 1)
    # The division can round across a bin edge: restore bins[i] <= y < bins[i + 1].
    i = jnp.where((i > 0) & (bins[i] > y), i - 1, i)
    i = jnp.where((i < n - 1) & (bins[jnp.minimum(i + 1, n - 1)] <= y), i + 1, i)
    above = jnp.where(bins[i] >= y, i, jnp.minimum(i + 1, n - 1))
    equal = i == above
    d_below = jnp.where(equal, 1.0, jnp.abs(bins[i] - y))
    d_above = jnp.where(equal, 1.0, jnp.abs(bins[above] - y))
    total = d_below + d_above
    return i, above, d_above / total, d_below / total


def twohot_log_prob(logits: Array, target: Array, bins: Array) -> Array:
    """log p(target) of [..., n] logits at raw values [...] (twohot of symlog target).

    Equals sum(twohot_encode(symlog(target)) * log_softmax(logits)) but gathers the two
    bins instead of building [..., n] one-hots: 3x faster on a CPU, where these heads over
    every imagined step were a large part of the update.
    """
    below, above, w_below, w_above = _twohot_pair(symlog(target), bins)
    take = lambda i: jnp.take_along_axis(logits, i[..., None], -1)[..., 0]
    lse = jax.nn.logsumexp(logits, -1)
    return w_below * take(below) + w_above * take(above) - lse


def twohot_mean(logits: Array, bins: Array) -> Array:
    """[..., n] logits -> symexp(E_p[b]) [...]; the expectation is in symlog space."""
    return symexp((jax.nn.softmax(logits, -1) * bins).sum(-1))


# --- observation losses and the continue head ---------------------------------------


def symlog_mse(pred: Array, target: Array) -> Array:
    """sum_dims (pred - symlog(target))^2 of [..., D] -> [...]; pred is in symlog space."""
    return ((pred - symlog(target)) ** 2).sum(-1)


def image_mse(pred: Array, image: Array) -> Array:
    """sum over H, W, C of (pred - image/255)^2; image uint8 [..., H, W, 3] -> [...]."""
    target = image.astype(jnp.float32) / 255.0
    return ((pred - target) ** 2).sum((-3, -2, -1))


def bernoulli_log_prob(logit: Array, target: Array) -> Array:
    """log p(target) of a Bernoulli with [...] logits; target in {0, 1}."""
    return target * jax.nn.log_sigmoid(logit) + (1 - target) * jax.nn.log_sigmoid(
        -logit
    )


def bernoulli_mode(logit: Array) -> Array:
    """1 where logit > 0 else 0 (float)."""
    return (logit > 0).astype(jnp.float32)


# --- actor distributions ------------------------------------------------------------


class ActionDist(NamedTuple):
    """Discrete: unimixed ``logits`` [..., A]. Continuous: Normal ``mean``/``std`` [..., A]."""

    logits: Array | None
    mean: Array | None
    std: Array | None


def discrete_dist(raw: Array, mix: float) -> ActionDist:
    """[..., A] raw logits -> one-hot categorical with 1% unimix."""
    return ActionDist(unimix(raw, mix), None, None)


def normal_dist(raw: Array, min_std: float, max_std: float) -> ActionDist:
    """[..., 2A] raw -> Normal(tanh(mu), (max-min) sigmoid(s + 2) + min), not squashed."""
    mu, s = jnp.split(raw.astype(jnp.float32), 2, -1)
    std = (max_std - min_std) * jax.nn.sigmoid(s + 2.0) + min_std
    return ActionDist(None, jnp.tanh(mu), std)


def action_sample(dist: ActionDist, key: Array) -> Array:
    """Differentiable sample [..., A]: straight-through one-hot or reparameterised Normal."""
    if dist.logits is not None:
        return onehot_st_sample(key, dist.logits)
    return dist.mean + dist.std * jax.random.normal(key, dist.mean.shape)


def action_mode(dist: ActionDist) -> Array:
    """Deterministic action [..., A]: one-hot argmax or the Normal mean."""
    if dist.logits is not None:
        return onehot_mode(dist.logits)
    return dist.mean


def action_log_prob(dist: ActionDist, action: Array) -> Array:
    """log pi(action) -> [...]; Normal dims are independent (summed)."""
    if dist.logits is not None:
        return cat_log_prob(dist.logits, action)
    z = (action - dist.mean) / dist.std
    return (-0.5 * z**2 - jnp.log(dist.std) - 0.5 * jnp.log(2 * jnp.pi)).sum(-1)


def action_entropy(dist: ActionDist) -> Array:
    """Entropy -> [...]: categorical, or the sum of per-dim Normal entropies."""
    if dist.logits is not None:
        return cat_entropy(dist.logits)
    return (0.5 * jnp.log(2 * jnp.pi * jnp.e) + jnp.log(dist.std)).sum(-1)
