"""Episodic wrapper: time limit, reset on the step after ``is_last``, per-episode contexts."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from envs.base import Env, EnvState, Physics

Array = jax.Array


def _tree_where(pred: Array, a, b):
    return jax.tree.map(lambda x, y: jnp.where(pred, x, y), a, b)


def make_env(
    physics: Physics, pixels: bool = False, time_limit_terminal: bool = True
) -> Env:
    """Wrap a Physics record into an episodic Env (DreamerV3 row conventions)."""
    empty_image = jnp.zeros((0,), jnp.uint8)

    def _image(phys, context):
        return physics.render(phys, context) if pixels else empty_image

    def _first_row(phys, context, pool, order, ptr, key) -> EnvState:
        zero_terms = jax.tree.map(jnp.zeros_like, physics.reward_terms(phys))
        return EnvState(
            physics=phys,
            obs=physics.observe(phys),
            image=_image(phys, context),
            reward=jnp.zeros((), jnp.float32),
            is_first=jnp.ones((), bool),
            is_last=jnp.zeros((), bool),
            is_terminal=jnp.zeros((), bool),
            t=jnp.zeros((), jnp.int32),
            context=context,
            ctx_pool=pool,
            ctx_order=order,
            ctx_ptr=ptr,
            ep_return=jnp.zeros((), jnp.float32),
            reward_terms=zero_terms,
            ep_reward_terms=zero_terms,
            key=key,
        )

    def reset(key: Array, ctx_pool: Array) -> EnvState:
        """(key, ctx_pool[P, C]) -> first row of an episode in context ctx_pool[order[0]]."""
        k_order, k_phys, key = jax.random.split(key, 3)
        order = jax.random.permutation(k_order, ctx_pool.shape[0]).astype(jnp.int32)
        context = ctx_pool[order[0]]
        phys = physics.reset(k_phys, context)
        return _first_row(phys, context, ctx_pool, order, jnp.ones((), jnp.int32), key)

    def _next_episode(state: EnvState) -> EnvState:
        # Walk the pool in a shuffled order and reshuffle after each full pass
        # (the authors' per-worker round robin, docs/method.md 9.3).
        k_order, k_phys, key = jax.random.split(state.key, 3)
        pool_size = state.ctx_pool.shape[0]
        wrap = state.ctx_ptr >= pool_size
        order = jnp.where(
            wrap,
            jax.random.permutation(k_order, pool_size).astype(jnp.int32),
            state.ctx_order,
        )
        ptr = jnp.where(wrap, 0, state.ctx_ptr)
        context = state.ctx_pool[order[ptr]]
        phys = physics.reset(k_phys, context)
        return _first_row(phys, context, state.ctx_pool, order, ptr + 1, key)

    def _advance(state: EnvState, action: Array) -> EnvState:
        phys, reward, terminated = physics.step(state.physics, action, state.context)
        terms = physics.reward_terms(phys)
        t = state.t + 1
        truncated = t >= physics.episode_length
        is_last = terminated | truncated
        is_terminal = terminated | (truncated & time_limit_terminal)
        return state.replace(
            physics=phys,
            obs=physics.observe(phys),
            image=_image(phys, state.context),
            reward=reward.astype(jnp.float32),
            is_first=jnp.zeros((), bool),
            is_last=is_last,
            is_terminal=is_terminal,
            t=t,
            ep_return=state.ep_return + reward,
            reward_terms=terms,
            ep_reward_terms=jax.tree.map(jnp.add, state.ep_reward_terms, terms),
        )

    def step(state: EnvState, action: Array) -> EnvState:
        """(state, action[A]) -> next row; after is_last the next row is a reset (is_first)."""
        # Both branches run under vmap anyway; a select keeps the step branch-free.
        return _tree_where(state.is_last, _next_episode(state), _advance(state, action))

    return Env(
        physics=physics,
        obs_size=physics.obs_size,
        action_size=physics.action_size,
        discrete=physics.discrete,
        pixels=pixels,
        episode_length=physics.episode_length,
        contexts=physics.contexts,
        reset=reset,
        step=step,
    )
