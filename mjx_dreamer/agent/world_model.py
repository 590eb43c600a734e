"""World model: encoder, RSSM, decoder, reward and continue heads, and its loss.

``make_world_model`` returns a record of pure functions over one params dict
``{"encoder", "rssm", "decoder", "reward", "cont"}`` (all trained by the model optimiser).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import chex
import flax.linen as nn
import jax
import jax.numpy as jnp

from mjx_dreamer.agent import dists
from mjx_dreamer.agent import rssm as rssm_lib
from mjx_dreamer.agent.context import (
    decoder_targets,
    encoder_inputs,
    head_features,
    observed_targets,
)
from mjx_dreamer.agent.nets import (
    MLP,
    ConvEncoder,
    Head,
    ImageDecoder,
    Linear,
    OneHotBlock,
    symexp,
    symlog,
)
from mjx_dreamer.agent.rssm import RSSM, RSSMState, features_onehot
from mjx_dreamer.agent.transition import Transition
from mjx_dreamer.config import ModelConfig

Array = jax.Array
Params = Any
sg = jax.lax.stop_gradient


class Encoder(nn.Module):
    """(vector [..., V] | None, image [..., 64, 64, 3] | None) -> embedding [..., E]."""

    layers: int
    units: int
    depth: int
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, vec: Array | None, image: Array | None) -> Array:
        parts = []
        if image is not None:
            parts.append(ConvEncoder(self.depth, self.dtype)(image))
        if vec is not None:  # the agent's only input symlog (docs/method.md 8.1)
            parts.append(MLP(self.layers, self.units, self.dtype)(symlog(vec)))
        return jnp.concatenate(parts, -1).astype(jnp.float32)


class Decoder(nn.Module):
    """[..., F] -> predictions by key: image mean, vector keys in symlog space."""

    vec_keys: tuple[tuple[str, int], ...]
    pixels: bool
    layers: int
    units: int
    depth: int
    dtype: Any = jnp.float32
    onehot: OneHotBlock | None = None  # of feat, for the vector trunk's first layer

    @nn.compact
    def __call__(self, feat: Array) -> dict[str, Array]:
        out = {}
        if self.pixels:
            out["image"] = ImageDecoder(self.depth, dtype=self.dtype)(feat)
        if self.vec_keys:  # one shared trunk for all vector keys
            h = MLP(self.layers, self.units, self.dtype, self.onehot)(feat)
            for key, size in self.vec_keys:
                out[key] = Linear(size, 1.0, self.dtype, name=f"out_{key}")(h)
        return out


class WorldModel(NamedTuple):
    """Record of pure world-model functions (batch-major [B, T] at the public edge)."""

    init: Callable  # (key) -> params
    embed: Callable  # (params, obs, image, context) -> [..., E]
    initial: Callable  # (params, n) -> RSSMState [n, ...]
    obs_step: Callable  # (params, prev, prev_action, embed, is_first, ctx, key) -> post
    img_step: Callable  # (params, prev, action, context, key) -> RSSMState
    features: Callable  # (state, context) -> [..., F]
    reward: Callable  # (params, state, context) -> mean reward [...]
    cont: Callable  # (params, state, context) -> mode of the continue flag [...]
    cont_logit: Callable  # (params, state, context) -> logit of the continue flag [...]
    decode: Callable  # (params, state, context) -> {key: mean prediction}
    log_probs: Callable  # (params, post, context, obs, image, reward) -> {key: [...]}
    observe: Callable  # (params, batch [B, T], key) -> post [B, T, ...]
    imagine: Callable  # (params, start [M], policy, context [M, C], horizon, key)
    imagine_with_actions: Callable  # (params, start [B], actions [H, B, A], c, key)
    loss: Callable  # (params, batch [B, T], key) -> (loss, (post [B, T], metrics))
    # As imagine with policy -> (action, aux); also returns aux [H+1, M, ...].
    imagine_aux: Callable


def weighted_loss(losses: dict[str, Array], scales: dict[str, float]) -> Array:
    """Mean of sum_k scales[k] * losses[k] [T, B]; every loss needs its own scale."""
    # As DreamerV3 asserts: a loss without a scale is an error, not a silent 1.
    if losses.keys() != scales.keys():
        raise ValueError(
            f"world-model losses {sorted(losses)} do not match the scales {sorted(scales)}"
        )
    return sum(scales[k] * v for k, v in losses.items()).mean()


def reconstruction_losses(
    preds: dict[str, Array], targets: dict[str, Array]
) -> dict[str, Array]:
    """Per-key decoder losses [T, B]: MSE on pixels, symlog MSE on vectors."""
    return {
        k: dists.image_mse(preds[k], t)
        if k == "image"
        else dists.symlog_mse(preds[k], t)
        for k, t in targets.items()
    }


def kl_losses(
    post_logit: Array, prior_logit: Array, free_bits: float
) -> dict[str, Array]:
    """KL balancing [T, B]: ``dyn`` trains the prior, ``rep`` the posterior."""
    # Free bits clip the KL summed over latents per (t, b), before any averaging.
    dyn = dists.cat_kl(sg(post_logit), prior_logit)
    rep = dists.cat_kl(post_logit, sg(prior_logit))
    return {"dyn": jnp.maximum(free_bits, dyn), "rep": jnp.maximum(free_bits, rep)}


def _time_major(x: Array) -> Array:
    return jnp.swapaxes(x, 0, 1)


def make_world_model(
    m: ModelConfig,
    mode: str,
    obs_size: int,
    action_size: int,
    pixels: bool,
    context_dim: int,
) -> WorldModel:
    """Build the world model of context ``mode`` for the given sizes (all static)."""
    dtype = jnp.bfloat16 if m.compute_dtype == "bfloat16" else jnp.float32
    bins = dists.twohot_bins(m.bins)
    A, C = action_size, context_dim
    dummy_img = jnp.zeros((1, 64, 64, 3) if pixels else (1, 0), jnp.uint8)
    dummy = (jnp.zeros((1, obs_size)), dummy_img, jnp.zeros((1, C)))
    shapes = decoder_targets(*dummy, mode, pixels)
    vec_keys = tuple((k, v.shape[-1]) for k, v in shapes.items() if k != "image")
    # One scale per loss term: the decoder's targets, reward, continue, the two KLs.
    scales = dict.fromkeys(shapes, 1.0) | dict(reward=1.0, cont=1.0)
    scales |= dict(dyn=m.dyn_scale, rep=m.rep_scale)

    encoder = Encoder(m.enc_layers, m.enc_units, m.cnn_depth, dtype)
    block = features_onehot(m)  # None: the matmul everywhere
    gather = block is not None
    rssm = RSSM(m.deter, m.hidden, m.stoch, m.classes, m.unimix, mode, dtype, gather)
    decoder = Decoder(
        vec_keys, pixels, m.dec_layers, m.dec_units, m.cnn_depth, dtype, block
    )
    reward_head = Head(m.head_layers, m.head_units, m.bins, 0.0, dtype, block)
    cont_head = Head(m.head_layers, m.head_units, 1, 1.0, dtype, block)

    def features(state: RSSMState, context: Array) -> Array:
        return head_features(state.deter, state.stoch, context, mode)

    def embed(params, obs, image, context):
        vec, img = encoder_inputs(obs, image, context, mode, pixels)
        return encoder.apply({"params": params["encoder"]}, vec, img)

    def init(key: Array) -> Params:
        k_enc, k_rssm, k_dec, k_rew, k_cont, k_s = jax.random.split(key, 6)
        vec, img = encoder_inputs(*dummy, mode, pixels)
        p_enc = encoder.init(k_enc, vec, img)["params"]
        e = encoder.apply({"params": p_enc}, vec, img)
        start = RSSMState(
            jnp.zeros((1, m.deter)),
            jnp.zeros((1, m.stoch, m.classes)),
            jnp.zeros((1, m.stoch, m.classes)),
        )
        args = (start, jnp.zeros((1, A)), e, jnp.ones((1,), bool), dummy[2], k_s)
        p_rssm = rssm.init(k_rssm, *args)["params"]
        feat = features(start, dummy[2])
        return {
            "encoder": p_enc,
            "rssm": p_rssm,
            "decoder": decoder.init(k_dec, feat)["params"],
            "reward": reward_head.init(k_rew, feat)["params"],
            "cont": cont_head.init(k_cont, feat)["params"],
        }

    def initial(params, n: int) -> RSSMState:
        return rssm_lib.initial_state(rssm, params["rssm"], n)

    def obs_step(params, prev, prev_action, emb, is_first, context, key):
        return rssm.apply(
            {"params": params["rssm"]},
            *(prev, prev_action, emb, is_first, context, key),
            method=RSSM.obs_step,
        )

    def img_step(params, prev, action, context, key):
        return rssm.apply(
            {"params": params["rssm"]}, prev, action, context, key, method=RSSM.img_step
        )

    def reward_logits(params, state, context):
        return reward_head.apply({"params": params["reward"]}, features(state, context))

    def cont_logit(params, state, context):
        feat = features(state, context)
        return cont_head.apply({"params": params["cont"]}, feat)[..., 0]

    def reward(params, state, context):
        return dists.twohot_mean(reward_logits(params, state, context), bins)

    def cont(params, state, context):
        return dists.bernoulli_mode(cont_logit(params, state, context))

    def decode(params, state, context):
        preds = decoder.apply({"params": params["decoder"]}, features(state, context))
        return {k: v if k == "image" else symexp(v) for k, v in preds.items()}

    def log_probs(params, post, context, obs, image, reward):
        """Per-row log-likelihood terms of observed data under post [...]: the negated
        reconstruction and reward losses of ``loss`` (same scales) and ``kl`` = KL(post ||
        prior) without free bits (agent/context.py's observed targets)."""
        preds = decoder.apply({"params": params["decoder"]}, features(post, context))
        targets = observed_targets(obs, image, context, mode, pixels)
        out = {k: -v for k, v in reconstruction_losses(preds, targets).items()}
        logits = reward_logits(params, post, context)
        out["reward"] = dists.twohot_log_prob(logits, reward, bins)
        prior = rssm.apply({"params": params["rssm"]}, post.deter, method=RSSM.prior)
        out["kl"] = dists.cat_kl(post.logit, prior.logit)
        return out

    def posterior(params, batch: Transition, key):
        """-> (post, prior) time-major [T, B, ...]."""
        B, T = batch.is_first.shape
        chex.assert_shape([batch.obs], (B, T, obs_size))
        chex.assert_shape([batch.action], (B, T, A))
        chex.assert_shape([batch.context], (B, T, C))
        chex.assert_shape([batch.reward, batch.is_terminal], (B, T))
        emb = embed(params, batch.obs, batch.image, batch.context)
        # WM step t consumes a_{t-1}: shift right, zero in front (docs/method.md 2).
        prev_action = jnp.concatenate(
            [jnp.zeros_like(batch.action[:, :1]), batch.action[:, :-1]], 1
        )
        xs = (emb, prev_action, batch.is_first, batch.context)
        return rssm_lib.observe(
            rssm,
            params["rssm"],
            *map(_time_major, xs),
            key=key,
            unroll=m.scan_unroll,
            taps=m.observe_taps == "on",
        )

    def observe(params, batch: Transition, key) -> RSSMState:
        post, _ = posterior(params, batch, key)
        return jax.tree.map(_time_major, post)

    def imagine(params, start, policy, context, horizon, key):
        return rssm_lib.imagine(
            rssm, params["rssm"], start, policy, context, horizon, key, m.scan_unroll
        )

    def imagine_aux(params, start, policy, context, horizon, key):
        return rssm_lib.imagine_aux(
            rssm, params["rssm"], start, policy, context, horizon, key, m.scan_unroll
        )

    def imagine_with_actions(params, start, actions, context, key):
        return rssm_lib.imagine_actions(
            rssm, params["rssm"], start, actions, context, key
        )

    def loss(params, batch: Transition, key):
        post, prior = posterior(params, batch, key)
        data = jax.tree.map(_time_major, batch)
        context = data.context
        preds = decoder.apply({"params": params["decoder"]}, features(post, context))
        targets = decoder_targets(data.obs, data.image, context, mode, pixels)
        losses = reconstruction_losses(preds, targets)
        logits = reward_logits(params, post, context)
        losses["reward"] = -dists.twohot_log_prob(logits, data.reward, bins)
        n = 1.0 - data.is_terminal.astype(jnp.float32)
        losses["cont"] = -dists.bernoulli_log_prob(cont_logit(params, post, context), n)
        losses |= kl_losses(post.logit, prior.logit, m.free_bits)
        total = weighted_loss(losses, scales)
        metrics = {f"wm/loss_{k}": v.mean() for k, v in losses.items()}
        metrics["wm/loss"] = total
        metrics["wm/kl"] = dists.cat_kl(post.logit, prior.logit).mean()
        metrics["wm/post_ent"] = dists.cat_entropy(post.logit).sum(-1).mean()
        metrics["wm/prior_ent"] = dists.cat_entropy(prior.logit).sum(-1).mean()
        metrics["wm/reward_pred"] = dists.twohot_mean(logits, bins).mean()
        return total, (jax.tree.map(_time_major, post), metrics)

    return WorldModel(
        init=init,
        embed=embed,
        initial=initial,
        obs_step=obs_step,
        img_step=img_step,
        features=features,
        reward=reward,
        cont=cont,
        cont_logit=cont_logit,
        decode=decode,
        log_probs=log_probs,
        observe=observe,
        imagine=imagine,
        imagine_with_actions=imagine_with_actions,
        loss=loss,
        imagine_aux=imagine_aux,
    )
