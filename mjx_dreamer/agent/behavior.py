"""Actor-critic in imagination: actor, twohot critic, lambda-returns, return normalisation.

Follows docs/method.md 5 (DreamerV3-2023 ``ImagActorCritic`` + ``VFunction``).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import chex
import jax
import jax.numpy as jnp

from mjx_dreamer.agent import dists
from mjx_dreamer.agent.nets import Head
from mjx_dreamer.agent.rssm import RSSMState, features_onehot
from mjx_dreamer.agent.world_model import WorldModel
from mjx_dreamer.config import ModelConfig

Array = jax.Array
Params = Any
sg = jax.lax.stop_gradient


class ImagTraj(NamedTuple):
    """One imagined rollout from M starts (time-major)."""

    state: RSSMState  # [H+1, M, ...]
    action: Array  # [H+1, M, A] a_k sampled at s_k
    reward: Array  # [H+1, M] r_k (index 0 is not used)
    cont: Array  # [H+1, M] n_0 = 1 - is_terminal(start), n_k = mode(cont head)
    weight: Array  # [H+1, M] cumprod(gamma n) / gamma
    value: Array  # [H+1, M] fast-critic mean
    context: Array  # [H+1, M, C] the start row's context, constant along the rollout


def lambda_return(
    reward: Array, cont: Array, value: Array, gamma: float, lam: float
) -> Array:
    """R_H = v_H, R_k = r_{k+1} + gamma n_{k+1} ((1-lam) v_{k+1} + lam R_{k+1}) -> [H, M].

    Inputs are [H+1, M]; reward[0] and cont[0] are not used.
    """
    disc = gamma * cont[1:]
    interm = reward[1:] + disc * (1.0 - lam) * value[1:]

    def step(ret_next, xs):
        inter, d = xs
        ret = inter + d * lam * ret_next
        return ret, ret

    _, ret = jax.lax.scan(step, value[-1], (interm, disc), reverse=True)
    return ret


def return_weights(cont: Array, gamma: float) -> Array:
    """w_k = prod_{j<=k} (gamma n_j) / gamma of [H+1, M], so w_0 = n_0."""
    return jnp.cumprod(gamma * cont, 0) / gamma


def retnorm_update(
    lo: Array, hi: Array, ret: Array, decay: float, perc_lo: float, perc_hi: float
) -> tuple[Array, Array]:
    """EMA of the P5/P95 return percentiles (from 0, no bias correction) -> (lo, hi)."""
    ret = sg(ret).reshape(-1)
    new_lo = decay * lo + (1.0 - decay) * jnp.percentile(ret, perc_lo)
    new_hi = decay * hi + (1.0 - decay) * jnp.percentile(ret, perc_hi)
    return new_lo, new_hi


def retnorm_scale(lo: Array, hi: Array, limit: float) -> Array:
    """S = max(limit, hi - lo)."""
    return jnp.maximum(limit, hi - lo)


@functools.partial(jax.custom_vjp, nondiff_argnums=(0,))
def split_grad(f: Callable, params: Params, x: Array) -> tuple[Array, Array]:
    """y = f(params, x) computed once -> (y_x, y_p): y_x carries d/dx only, y_p d/dparams.

    The actor loss needs the critic's value with its gradient to the imagined states,
    the critic loss the same outputs with their gradient to the critic's parameters;
    one forward pass serves both (each half of the backward pass runs once).
    """
    y = f(params, x)
    return y, y


def _split_fwd(f, params, x):
    y, vjp = jax.vjp(f, params, x)
    return (y, y), vjp


def _split_bwd(f, vjp, cts):
    ct_x, ct_p = cts
    return vjp(ct_p)[0], vjp(ct_x)[1]  # XLA drops the unused half of each


split_grad.defvjp(_split_fwd, _split_bwd)


class Behavior(NamedTuple):
    """Record of pure actor-critic functions."""

    init_actor: Callable  # (key) -> actor params
    init_critic: Callable  # (key) -> critic params
    policy: Callable  # (actor params, feat [..., F]) -> ActionDist
    value: Callable  # (critic params, feat [..., F]) -> mean value [...]
    actor_loss: Callable  # (actor, wm, critic, start [M], context, n0, lo, hi, key)
    critic_loss: Callable  # (critic, slow critic, traj, ret [H, M]) -> (loss, metrics)
    # ((actor, critic), wm, slow critic, start [M], context, n0, lo, hi, key): both
    # losses summed, the critic run once over the rollout (what the update calls)
    actor_critic_loss: Callable


def make_behavior(
    m: ModelConfig, wm: WorldModel, action_size: int, discrete: bool, feat_dim: int
) -> Behavior:
    """Build actor and critic of model config ``m`` (static sizes and constants)."""
    dtype = jnp.bfloat16 if m.compute_dtype == "bfloat16" else jnp.float32
    bins = dists.twohot_bins(m.bins)
    gamma, lam, H = m.discount, m.lam, m.horizon
    # The actor's raw output: logits [..., A] or (mu, sigma) raw [..., 2A].
    raw = action_size if discrete else 2 * action_size
    block = features_onehot(m)  # of feat = wm.features, for the first layers
    actor = Head(m.head_layers, m.head_units, raw, 1.0, dtype, block)
    critic = Head(m.head_layers, m.head_units, m.bins, 0.0, dtype, block)
    dummy = jnp.zeros((1, feat_dim))

    def policy(params, feat: Array) -> dists.ActionDist:
        raw = actor.apply({"params": params}, feat)
        if discrete:
            return dists.discrete_dist(raw, m.unimix)
        return dists.normal_dist(raw, m.actor_min_std, m.actor_max_std)

    def value(params, feat: Array) -> Array:
        return dists.twohot_mean(critic.apply({"params": params}, feat), bins)

    def imagine(actor_params, wm_params, critic_params, start, context, n0, key):
        """Roll H steps from start [M] with pi(sg s_k) -> (ImagTraj [H+1, M], pi_k, logits).

        pi_k is the policy's distribution at s_k as the rollout computed it (with the
        actor's gradient), for the entropy term: running the actor on the same sg(s_k)
        again costs as much as its forward and backward pass over the rollout. logits
        [H+1, M, bins] are the critic's at sg(s_k), with the critic's gradient.
        """
        ctx = jnp.broadcast_to(context, (H + 1,) + context.shape)

        def act(state, k):
            feat = sg(wm.features(state, context))  # the action keeps its gradient
            dist = policy(actor_params, feat)
            return dists.action_sample(dist, k), dist

        states, actions, dist = wm.imagine_aux(wm_params, start, act, context, H, key)
        # reward[0] is never read and cont[0] is n0: the heads run on s_1..s_H only.
        later = jax.tree.map(lambda x: x[1:], states)
        reward = wm.reward(wm_params, later, ctx[1:])
        reward = jnp.concatenate([jnp.zeros_like(reward[:1]), reward], 0)
        cont = wm.cont(wm_params, later, ctx[1:])
        cont = jnp.concatenate([n0[None].astype(cont.dtype), cont], 0)
        weight = return_weights(cont, gamma)
        feat = wm.features(states, ctx)
        apply = lambda p, x: critic.apply({"params": p}, x)
        # logits for the actor (gradient to the states) and for the critic loss
        # (gradient to the critic's parameters): one forward pass.
        logits, critic_logits = split_grad(apply, critic_params, feat)
        val = dists.twohot_mean(logits, bins)
        traj = ImagTraj(states, actions, reward, cont, weight, val, ctx)
        return traj, dist, critic_logits

    def actor_terms(
        actor_params, wm_params, critic_params, start, context, n0, lo, hi, key
    ):
        """Imagine, then REINFORCE (discrete) or dynamics backprop (continuous) loss."""
        chex.assert_rank([start.deter, context], 2)
        chex.assert_shape(n0, start.deter.shape[:1])
        # REINFORCE needs no gradient through the rollout: cut it at the params.
        roll_params = sg(actor_params) if discrete else actor_params
        traj, rollout_dist, critic_logits = imagine(
            roll_params, wm_params, critic_params, start, context, n0, key
        )
        ret = lambda_return(traj.reward, traj.cont, traj.value, gamma, lam)
        lo, hi = retnorm_update(
            lo, hi, ret, m.retnorm_decay, m.retnorm_lo, m.retnorm_hi
        )
        scale = retnorm_scale(lo, hi, m.retnorm_limit)
        adv = (ret - traj.value[:-1]) / scale  # offsets cancel: (R - lo)/S - (v - lo)/S
        if discrete:  # the rollout ran on sg(params): evaluate pi with its gradient
            feat = sg(wm.features(traj.state, traj.context))[:-1]
            dist = policy(actor_params, feat)
            logpi = dists.action_log_prob(dist, sg(traj.action[:-1]))
            pg = -logpi * sg(adv)
        else:  # pi(sg s_k) of the rollout: the same values and actor gradient
            dist = jax.tree.map(lambda x: x[:-1], rollout_dist)
            pg = -adv
        ent = dists.action_entropy(dist)
        loss = (sg(traj.weight[:-1]) * (pg - m.actor_entropy * ent)).mean()
        metrics = {
            "actor/loss": loss,
            "actor/ent": ent.mean(),
            "ret/lo": lo,
            "ret/hi": hi,
            "ret/scale": scale,
            "ret/mean": ret.mean(),
            "adv/mean": adv.mean(),
            "adv/std": adv.std(),
            "imag/reward": traj.reward[1:].mean(),
            "imag/cont": traj.cont[1:].mean(),
            "imag/weight": traj.weight.mean(),
            "value/mean": traj.value.mean(),
        }
        if not discrete:
            metrics["actor/std"] = dist.std.mean()
        aux = (jax.tree.map(sg, traj), sg(ret), lo, hi, metrics)
        return loss, aux, critic_logits

    def actor_loss(
        actor_params, wm_params, critic_params, start, context, n0, lo, hi, key
    ):
        """-> (loss, (sg traj [H+1, M], sg ret [H, M], lo, hi, metrics))."""
        args = (actor_params, wm_params, sg(critic_params), start, context, n0)
        loss, aux, _ = actor_terms(*args, lo, hi, key)
        return loss, aux

    def critic_terms(logits, slow_params, traj: ImagTraj, ret: Array):
        """-log p(sg R) - reg log p(sg slow mean) of logits [H, M, bins], sg(w)-weighted."""
        feat = sg(wm.features(traj.state, traj.context))[:-1]
        slow = dists.twohot_mean(critic.apply({"params": slow_params}, feat), bins)
        loss = -dists.twohot_log_prob(logits, sg(ret), bins)
        loss -= m.slow_critic_reg * dists.twohot_log_prob(logits, sg(slow), bins)
        loss = (loss * sg(traj.weight[:-1])).mean()
        return loss, {"critic/loss": loss, "critic/slow_mean": slow.mean()}

    def critic_loss(critic_params, slow_params, traj: ImagTraj, ret: Array):
        """The critic loss over k < H, the critic run on the rollout's sg(s_k)."""
        feat = sg(wm.features(traj.state, traj.context))[:-1]
        logits = critic.apply({"params": critic_params}, feat)
        return critic_terms(logits, slow_params, traj, ret)

    def actor_critic_loss(
        params, wm_params, slow_params, start, context, n0, lo, hi, key
    ):
        """actor_loss + critic_loss with (actor, critic) = params: the same gradients.

        The critic's gradient comes from its loss only, the actor's from its own (the
        critic loss sees the rollout and returns through sg); the critic's forward
        pass over the rollout is shared (split_grad) -> (loss, aux of actor_loss).
        """
        actor_params, critic_params = params
        args = (actor_params, wm_params, critic_params, start, context, n0, lo, hi)
        a_loss, aux, logits = actor_terms(*args, key)
        traj, ret, *_, metrics = aux
        c_loss, c_metrics = critic_terms(logits[:-1], slow_params, traj, ret)
        return a_loss + c_loss, (*aux[:4], {**metrics, **c_metrics})

    def init_actor(key):
        return actor.init(key, dummy)["params"]

    def init_critic(key):
        return critic.init(key, dummy)["params"]

    return Behavior(
        init_actor,
        init_critic,
        policy,
        value,
        actor_loss,
        critic_loss,
        actor_critic_loss,
    )
