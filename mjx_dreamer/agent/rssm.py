"""RSSM (LN-GRU + 32x32 categorical latents) and its scan drivers (docs/method.md 4.2).

What the context mode changes in it (the GRU input) is in agent/context.py.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp

from mjx_dreamer.agent import dists, scan_taps
from mjx_dreamer.agent.context import dynamics_inputs
from mjx_dreamer.agent.nets import (
    LN_EPS,
    DenseLN,
    Linear,
    OneHotBlock,
    hidden_init,
    layer_norm_apply,
    onehot_gather,
)
from mjx_dreamer.agent.scan_taps import Tap
from mjx_dreamer.config import ModelConfig

Array = jax.Array
sg = jax.lax.stop_gradient
F32 = jnp.float32


class RSSMState(NamedTuple):
    """Latent state; leading dims vary ([B], [T, B], [H+1, M], ...)."""

    deter: Array  # [..., D] GRU state h
    stoch: Array  # [..., S, K] one-hot z (straight-through in training)
    logit: Array  # [..., S, K] unimixed logits of the distribution z came from


def features_onehot(m: ModelConfig) -> OneHotBlock | None:
    """head_features' one-hot z block (after h) where first layers gather it, else None."""
    if not onehot_gather(m.onehot_gather, m.compute_dtype):
        return None
    return (m.deter, m.stoch, m.classes)


# --- the RSSM module -----------------------------------------------------------------


class RSSM(nn.Module):
    """Recurrent state-space model (docs/method.md 4.2); sampling keys are explicit args."""

    deter: int
    hidden: int
    stoch: int
    classes: int
    unimix: float
    mode: str
    dtype: Any = jnp.float32
    onehot_gather: bool = False  # img_in's z rows gathered (nets.OneHotDense)

    def setup(self):
        d = self.dtype
        # dynamics_inputs: [flat z; a (; c)], the one-hot z first.
        block = (0, self.stoch, self.classes) if self.onehot_gather else None
        self.img_in = DenseLN(self.hidden, d, block)
        # One LN over all 3D gate outputs, no bias (DreamerV3's LN-GRU, not flax's GRU).
        self.gru = nn.Dense(
            3 * self.deter, use_bias=False, kernel_init=hidden_init(), dtype=d
        )
        self.gru_norm = nn.LayerNorm(epsilon=LN_EPS, dtype=jnp.float32)
        self.img_out = DenseLN(self.hidden, d)
        self.img_stats = Linear(self.stoch * self.classes, 1.0, d)
        self.obs_out = DenseLN(self.hidden, d)
        self.obs_stats = Linear(self.stoch * self.classes, 1.0, d)
        self.w0 = self.param("initial", nn.initializers.zeros, (self.deter,))

    def _logits(self, x: Array) -> Array:
        x = x.reshape(x.shape[:-1] + (self.stoch, self.classes))
        return dists.unimix(x, self.unimix)

    def _prior_logits(self, deter: Array) -> Array:
        return self._logits(self.img_stats(self.img_out(deter)))

    def initial(self, batch_shape: tuple[int, ...]) -> RSSMState:
        """Learned initial state: h0 = tanh(w0), z0 = mode of the prior at h0, zero logits."""
        # One row, then broadcast: the same for every batch row, and it runs inside
        # the observe scan (is_first resets), so it must not cost B rows of matmuls.
        deter = jnp.tanh(self.w0)
        stoch = dists.onehot_mode(self._prior_logits(deter[None]))[0]
        deter = jnp.broadcast_to(deter, batch_shape + deter.shape)
        stoch = jnp.broadcast_to(stoch, batch_shape + stoch.shape)
        logit = jnp.zeros(batch_shape + (self.stoch, self.classes), jnp.float32)
        return RSSMState(deter, stoch, logit)

    def gru_step(self, deter: Array, x: Array) -> Array:
        """LN-GRU: the reset gate scales the candidate; update bias -1 keeps the old h."""
        parts = self.gru(jnp.concatenate([deter, x.astype(deter.dtype)], -1))
        parts = self.gru_norm(parts.astype(jnp.float32))
        reset, cand, update = jnp.split(parts, 3, -1)
        reset = jax.nn.sigmoid(reset)
        cand = jnp.tanh(reset * cand)
        update = jax.nn.sigmoid(update - 1.0)
        return update * cand + (1.0 - update) * deter

    def _transition(self, prev: RSSMState, prev_action: Array, context: Array) -> Array:
        """h_t = f(h_{t-1}, z_{t-1}, a_{t-1} (, c)) -> deter [B, D]."""
        # Soft clip: a no-op for one-hot actions, bounds unsquashed Normal samples.
        action = prev_action * sg(1.0 / jnp.maximum(1.0, jnp.abs(prev_action)))
        x = self.img_in(dynamics_inputs(prev.stoch, action, context, self.mode))
        return self.gru_step(prev.deter, x)

    def img_step(
        self, prev: RSSMState, prev_action: Array, context: Array, key: Array
    ) -> RSSMState:
        """Prior step p(z_t | h_t), h_t = f(h_{t-1}, z_{t-1}, a_{t-1} (, c)) -> [B, ...]."""
        deter = self._transition(prev, prev_action, context)
        logit = self._prior_logits(deter)
        return RSSMState(deter, dists.onehot_st_sample(key, logit), logit)

    def prior(self, deter: Array) -> RSSMState:
        """Prior logits at given h [..., D] (its stoch is the mode: only logits train)."""
        logit = self._prior_logits(deter)
        return RSSMState(deter, dists.onehot_mode(logit), logit)

    def obs_step(
        self,
        prev: RSSMState,
        prev_action: Array,
        embed: Array,
        is_first: Array,
        context: Array,
        key: Array,
    ) -> RSSMState:
        """Posterior step q(z_t | h_t, e_t) with the is_first reset -> post [B, ...]."""
        part = self.embed_part(embed)
        return self.obs_step_part(prev, prev_action, part, is_first, context, key)

    def obs_step_part(
        self,
        prev: RSSMState,
        prev_action: Array,
        embed_part: Array,
        is_first: Array,
        context: Array,
        key: Array,
    ) -> RSSMState:
        """obs_step with the embedding given as embed_part(e_t) [B, H] -> post [B, ...]."""
        # The prior head is not run here: the observe scan's sequential path needs only
        # h_t and the posterior; prior logits for the KL come after, batched over T.
        first = is_first.astype(jnp.float32)
        keep = 1.0 - first
        init = self.initial(first.shape)
        prev = RSSMState(
            prev.deter * keep[..., None] + init.deter * first[..., None],
            prev.stoch * keep[..., None, None] + init.stoch * first[..., None, None],
            prev.logit * keep[..., None, None] + init.logit * first[..., None, None],
        )
        deter = self._transition(prev, prev_action * keep[..., None], context)
        return self.posterior_step(deter, embed_part, key)

    def embed_part(self, embed: Array) -> Array:
        """The embedding's share of obs_out's product, e W_e: [..., E] -> [..., H]."""
        # obs_out(concat[h, e]) = LN(h W_h + e W_e): e W_e does not depend on the
        # recurrence, so the observe scan computes it for all T steps at once, outside
        # the scan (one matmul, and one weight gradient instead of T accumulated ones).
        if self.is_initializing():  # create obs_out's parameters (their usual shapes)
            self.obs_out(jnp.zeros(embed.shape[:-1] + (self.deter + embed.shape[-1],)))
        kernel = self.obs_out.variables["params"]["Dense_0"]["kernel"][self.deter :]
        d = self.dtype  # products in the compute dtype, their sum in float32
        return jnp.dot(embed.astype(d), kernel.astype(d), preferred_element_type=F32)

    def _deter_part(self, deter: Array) -> Array:
        """The GRU state's share of obs_out's product, h W_h: [..., D] -> [..., H]."""
        kernel = self.obs_out.variables["params"]["Dense_0"]["kernel"][: self.deter]
        d = self.dtype
        return jnp.dot(deter.astype(d), kernel.astype(d), preferred_element_type=F32)

    def posterior_step(self, deter: Array, embed_part: Array, key: Array) -> RSSMState:
        """q(z_t | h_t, e_t) from h_t [..., D] and embed_part(e_t) [..., H] -> post."""
        params = self.obs_out.variables["params"]
        x = self._deter_part(deter) + embed_part
        x = layer_norm_apply(params["LayerNorm_0"], x)  # obs_out's own LN
        logit = self._logits(self.obs_stats(jax.nn.silu(x)))
        return RSSMState(deter, dists.onehot_st_sample(key, logit), logit)

    def __call__(self, prev, prev_action, embed, is_first, context, key):
        post = self.obs_step(prev, prev_action, embed, is_first, context, key)
        return post, self.prior(post.deter)  # init touches every submodule


# --- scan drivers (time-major inside) ------------------------------------------------


def observe_taps(rssm: RSSM) -> dict[str, Tap]:
    """The observe step's products whose weight gradients scan_taps takes once."""
    z = rssm.stoch * rssm.classes
    return {
        "img_in": Tap(
            ("img_in", "Dense_0"),
            "__call__",
            ("img_in", "Dense_0", "kernel"),
            None,
            rssm.hidden,
        ),
        "gru": Tap(("gru",), "__call__", ("gru", "kernel"), None, 3 * rssm.deter),
        "obs_deter": Tap(
            (), "_deter_part", ("obs_out", "Dense_0", "kernel"), rssm.deter, rssm.hidden
        ),
        "obs_stats": Tap(
            ("obs_stats", "Dense_0"),
            "__call__",
            ("obs_stats", "Dense_0", "kernel"),
            None,
            z,
        ),
    }


def initial_state(rssm: RSSM, params: Any, batch: int) -> RSSMState:
    """Learned initial latent broadcast to [batch, ...]."""
    return rssm.apply({"params": params}, (batch,), method=RSSM.initial)


def observe(
    rssm: RSSM,
    params: Any,
    embed: Array,
    prev_action: Array,
    is_first: Array,
    context: Array,
    key: Array,
    start: RSSMState | None = None,
    unroll: int = 1,
    taps: bool = False,
) -> tuple[RSSMState, RSSMState]:
    """Scan obs_step over [T, B, ...] inputs -> (post, prior), each [T, B, ...].

    taps: the scanned layers' weight gradients once after the scan (scan_taps).
    """
    T, B = is_first.shape
    if start is None:
        start = initial_state(rssm, params, B)

    def step(p, prev, xs):
        e_part, a, first, c, k = xs
        return rssm.apply(
            {"params": p}, prev, a, e_part, first, c, k, method=RSSM.obs_step_part
        )

    keys = jax.random.split(key, T)
    # The embedding's product for all T steps in one matmul (RSSM.embed_part).
    e_part = rssm.apply({"params": params}, embed, method=RSSM.embed_part)
    xs = (e_part, prev_action, is_first, context, keys)
    post = scan_taps.scan(
        step, observe_taps(rssm) if taps else {}, params, start, xs, unroll
    )
    prior = rssm.apply({"params": params}, post.deter, method=RSSM.prior)
    return post, prior


def imagine(
    rssm: RSSM,
    params: Any,
    start: RSSMState,
    policy: Callable[[RSSMState, Array], Array],
    context: Array,
    horizon: int,
    key: Array,
    unroll: int = 1,
) -> tuple[RSSMState, Array]:
    """Roll the prior from start [M, ...] with a_k = policy(s_k, key) -> [H+1, M, ...]."""
    with_aux = lambda s, k: (policy(s, k), ())
    states, actions, _ = imagine_aux(
        rssm, params, start, with_aux, context, horizon, key, unroll
    )
    return states, actions


def imagine_aux(
    rssm: RSSM,
    params: Any,
    start: RSSMState,
    policy: Callable[[RSSMState, Array], tuple[Array, Any]],
    context: Array,
    horizon: int,
    key: Array,
    unroll: int = 1,
) -> tuple[RSSMState, Array, Any]:
    """As imagine, with (a_k, aux_k) = policy(s_k, key) -> (states, actions, aux) [H+1, M].

    aux is whatever else the policy computed at s_k (e.g. the action distribution), so
    the caller need not run the policy network over the rollout a second time.
    """
    k_first, k_scan = jax.random.split(key)
    action0, aux0 = policy(start, k_first)

    def step(carry, k):
        state, action = carry
        k_img, k_act = jax.random.split(k)
        state = rssm.apply(
            {"params": params}, state, action, context, k_img, method=RSSM.img_step
        )
        action, aux = policy(state, k_act)
        return (state, action), (state, action, aux)

    keys = jax.random.split(k_scan, horizon)
    _, (states, actions, aux) = jax.lax.scan(
        step, (start, action0), keys, unroll=unroll
    )
    cat = lambda x0, xs: jnp.concatenate([x0[None], xs], 0)
    return (
        jax.tree.map(cat, start, states),
        cat(action0, actions),
        jax.tree.map(cat, aux0, aux),
    )


def imagine_actions(
    rssm: RSSM,
    params: Any,
    start: RSSMState,
    actions: Array,
    context: Array,
    key: Array,
) -> RSSMState:
    """Open-loop prior rollout with given actions [H, B, A] -> the H next states [H, B, ...]."""

    def step(state, xs):
        action, k = xs
        state = rssm.apply(
            {"params": params}, state, action, context, k, method=RSSM.img_step
        )
        return state, state

    keys = jax.random.split(key, actions.shape[0])
    _, states = jax.lax.scan(step, start, (actions, keys))
    return states
