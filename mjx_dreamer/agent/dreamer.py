"""The DreamerV3 / cRSSM agent: state pytree and a record of pure init/act/update functions.

One ``update`` = world-model step -> imagine from sg(post) with the updated world model ->
actor step -> critic step on the same trajectory -> slow-critic EMA (docs/method.md 6.1).
Everything is vmappable over a leading agent axis: the model config, the mode and the
sizes are closure constants.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import chex
import jax
import jax.numpy as jnp
import optax
from flax import struct

from mjx_dreamer.agent import dists
from mjx_dreamer.agent.behavior import Behavior, make_behavior
from mjx_dreamer.agent.context import feature_dim
from mjx_dreamer.agent.rssm import RSSMState
from mjx_dreamer.agent.transition import Transition
from mjx_dreamer.agent.world_model import WorldModel, make_world_model
from mjx_dreamer.config import ModelConfig

Array = jax.Array
Params = Any
sg = jax.lax.stop_gradient


@struct.dataclass
class AgentState:
    """All learned state of one agent."""

    wm: Params  # {"encoder", "rssm", "decoder", "reward", "cont"}
    actor: Params
    critic: Params
    slow_critic: Params
    wm_opt: optax.OptState
    actor_opt: optax.OptState
    critic_opt: optax.OptState
    retnorm_lo: Array  # [] f32 EMA of P5 of the lambda-returns
    retnorm_hi: Array  # [] f32 EMA of P95
    updates: Array  # [] i32 number of updates done


@struct.dataclass
class AgentParams:
    """What acting, evaluation and dreams need: the networks, no optimiser state."""

    wm: Params  # {"encoder", "rssm", "decoder", "reward", "cont"}
    actor: Params
    critic: Params  # not read by acting; kept so a run's values can be inspected


def acting_params(state: AgentState) -> AgentParams:
    """The parameters of an AgentState (any leading axes) that acting reads."""
    return AgentParams(wm=state.wm, actor=state.actor, critic=state.critic)


class PolicyCarry(NamedTuple):
    """Acting state per env."""

    latent: RSSMState  # [N, ...] last posterior
    prev_action: Array  # [N, A]


class Agent(NamedTuple):
    """Record of pure agent functions (plus the world model and behaviour records)."""

    init: Callable  # (key) -> AgentState
    initial_carry: Callable  # (params, n) -> PolicyCarry
    act: Callable  # (params, carry, obs, image, context, is_first, key, deterministic)
    random_action: Callable  # (key, n) -> [n, A]
    update: Callable  # (state, batch [B, T], key) -> (state, metrics)
    wm: WorldModel
    behavior: Behavior


def _optimizer(lr: float, eps: float, clip: float) -> optax.GradientTransformation:
    """Global-norm clip, then plain Adam (eps outside the sqrt), no schedule."""
    return optax.chain(optax.clip_by_global_norm(clip), optax.adam(lr, eps=eps))


def counterfactual_contexts(
    key: Array, context: Array, fraction: float
) -> tuple[Array, Array]:
    """Replace round(fraction M) random rows of context [M, C] -> (context, mask [M])."""
    # Uniform per dim in the batch's [min, max]: a dim fixed by the setting stays fixed.
    k_mask, k_ctx = jax.random.split(key)
    M = context.shape[0]
    lo, hi = context.min(0), context.max(0)
    sampled = lo + (hi - lo) * jax.random.uniform(k_ctx, context.shape)
    mask = jax.random.permutation(k_mask, M) < round(fraction * M)
    return jnp.where(mask[:, None], sampled, context), mask


def apply_gradients(
    tx: optax.GradientTransformation, grads: Params, opt: optax.OptState, params: Params
) -> tuple[Params, optax.OptState]:
    """One optimiser step -> (params, opt state)."""
    upd, opt = tx.update(grads, opt, params)
    return optax.apply_updates(params, upd), opt


def slow_critic_ema(
    critic: Params, slow: Params, updates: Array, fraction: float
) -> Params:
    """Slow critic: a copy at the first update, afterwards an EMA with ``fraction``."""
    mix = jnp.where(updates == 0, 1.0, fraction)
    return jax.tree.map(lambda s, d: mix * s + (1.0 - mix) * d, critic, slow)


def imagination_starts(
    post: RSSMState, batch: Transition
) -> tuple[RSSMState, Array, Array]:
    """Every posterior state of a [B, T] batch as a start -> (start [M], context [M, C],
    continue weight n0 [M]) with M = B * T; the starts carry no gradient."""
    flat = lambda x: sg(x).reshape((-1,) + x.shape[2:])
    n0 = 1.0 - flat(batch.is_terminal).astype(jnp.float32)
    return jax.tree.map(flat, post), flat(batch.context), n0


def make_agent(
    m: ModelConfig,
    mode: str,
    obs_size: int,
    action_size: int,
    discrete: bool,
    pixels: bool,
    context_dim: int,
) -> Agent:
    """Build the agent of model config ``m`` and context ``mode`` for these (static)
    env sizes."""
    A, C = action_size, context_dim
    wm = make_world_model(m, mode, obs_size, action_size, pixels, context_dim)
    beh = make_behavior(m, wm, action_size, discrete, feature_dim(m, mode, C))
    wm_tx = _optimizer(m.model_lr, m.model_eps, m.model_clip)
    actor_tx = _optimizer(m.actor_lr, m.actor_eps, m.actor_clip)
    critic_tx = _optimizer(m.critic_lr, m.critic_eps, m.critic_clip)

    def init(key: Array) -> AgentState:
        """Fresh params and optimiser states; the slow critic starts as a copy."""
        k_wm, k_actor, k_critic = jax.random.split(key, 3)
        wm_params = wm.init(k_wm)
        actor = beh.init_actor(k_actor)
        critic = beh.init_critic(k_critic)
        return AgentState(
            wm=wm_params,
            actor=actor,
            critic=critic,
            slow_critic=jax.tree.map(jnp.copy, critic),
            wm_opt=wm_tx.init(wm_params),
            actor_opt=actor_tx.init(actor),
            critic_opt=critic_tx.init(critic),
            retnorm_lo=jnp.zeros((), jnp.float32),
            retnorm_hi=jnp.zeros((), jnp.float32),
            updates=jnp.zeros((), jnp.int32),
        )

    # initial_carry and act read only .wm and .actor: they take an AgentState or the
    # AgentParams of an agent file alike.
    def initial_carry(params: AgentParams | AgentState, n: int) -> PolicyCarry:
        """Learned initial latent [n, ...] and a zero previous action [n, A]."""
        return PolicyCarry(wm.initial(params.wm, n), jnp.zeros((n, A), jnp.float32))

    def act(
        params: AgentParams | AgentState,
        carry: PolicyCarry,
        obs: Array,
        image: Array,
        context: Array,
        is_first: Array,
        key: Array,
        deterministic: bool = False,
    ) -> tuple[PolicyCarry, Array]:
        """Embed o_t [N, O], posterior step (reset on is_first [N]), sample a_t [N, A]."""
        N = is_first.shape[0]
        chex.assert_shape([obs], (N, obs_size))
        chex.assert_shape([context], (N, C))
        chex.assert_shape([carry.prev_action], (N, A))
        k_obs, k_act = jax.random.split(key)
        embed = wm.embed(params.wm, obs, image, context)
        latent = wm.obs_step(
            params.wm, carry.latent, carry.prev_action, embed, is_first, context, k_obs
        )
        latent = jax.tree.map(sg, latent)
        dist = beh.policy(params.actor, wm.features(latent, context))
        if deterministic:
            action = dists.action_mode(dist)
        elif discrete:  # exact one-hot for the env and replay
            action = dists.onehot_sample(k_act, dist.logits)
        else:
            action = dists.action_sample(dist, k_act)
        return PolicyCarry(latent, action), action

    def random_action(key: Array, n: int) -> Array:
        """Uniform one-hot [n, A] or U(-1, 1)^A (the prefill policy)."""
        if discrete:
            idx = jax.random.randint(key, (n,), 0, A)
            return jax.nn.one_hot(idx, A, dtype=jnp.float32)
        return jax.random.uniform(key, (n, A), jnp.float32, -1.0, 1.0)

    def update(
        state: AgentState, batch: Transition, key: Array
    ) -> tuple[AgentState, dict[str, Array]]:
        """One training update on a [B, T] window batch -> (state, scalar metrics)."""
        k_wm, k_imag = jax.random.split(key)
        wm_grad = jax.value_and_grad(wm.loss, has_aux=True)
        (_, (post, metrics)), grads = wm_grad(state.wm, batch, k_wm)
        metrics["wm/grad_norm"] = optax.tree.norm(grads)
        wm_params, wm_opt = apply_gradients(wm_tx, grads, state.wm_opt, state.wm)

        start, context, n0 = imagination_starts(post, batch)
        cf_metrics = {}
        if m.counterfactual_fraction > 0.0:  # static: off draws no extra keys
            k_cf = jax.random.fold_in(key, 1)
            context, mask = counterfactual_contexts(
                k_cf, context, m.counterfactual_fraction
            )
            cf_metrics["imag/counterfactual"] = mask.mean()

        # One gradient for both: the critic's forward pass over the rollout is shared.
        ac_grad = jax.value_and_grad(beh.actor_critic_loss, has_aux=True)
        args = (start, context, n0, state.retnorm_lo, state.retnorm_hi, k_imag)
        (_, (_, _, lo, hi, ac_metrics)), (a_grads, c_grads) = ac_grad(
            (state.actor, state.critic), wm_params, state.slow_critic, *args
        )
        ac_metrics["actor/grad_norm"] = optax.tree.norm(a_grads)
        ac_metrics["critic/grad_norm"] = optax.tree.norm(c_grads)
        actor, actor_opt = apply_gradients(
            actor_tx, a_grads, state.actor_opt, state.actor
        )
        critic, critic_opt = apply_gradients(
            critic_tx, c_grads, state.critic_opt, state.critic
        )
        slow = slow_critic_ema(
            critic, state.slow_critic, state.updates, m.slow_critic_fraction
        )
        new_state = AgentState(
            wm=wm_params,
            actor=actor,
            critic=critic,
            slow_critic=slow,
            wm_opt=wm_opt,
            actor_opt=actor_opt,
            critic_opt=critic_opt,
            retnorm_lo=lo,
            retnorm_hi=hi,
            updates=state.updates + 1,
        )
        return new_state, {**metrics, **ac_metrics, **cf_metrics}

    return Agent(init, initial_carry, act, random_action, update, wm, beh)


def env_agent(m: ModelConfig, mode: str, env) -> Agent:
    """make_agent for an env record's (static) sizes (envs.base.Env)."""
    return make_agent(
        m,
        mode,
        env.obs_size,
        env.action_size,
        env.discrete,
        env.pixels,
        env.contexts.dim,
    )
