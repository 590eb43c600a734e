"""The dream programs (paper Fig. 5, docs/method.md 8.3): collect episodes, then imagine.

Episodes run with the trained policy in their factual context; the posterior runs over
the first ``post_steps`` rows, then the prior rolls open-loop with the recorded actions.
The conditioning context (factual, extrapolated or counterfactual) replaces the factual
one for inference and imagination, encoder input included (concat); obs stay factual.
Rendering and measuring the dreams: analysis/dreams.py.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from mjx_dreamer.agent.transition import Transition
from mjx_dreamer.loop import rollout
from mjx_dreamer.loop.dream_plan import Plan

Array = jax.Array


def make_collect(env, agent, steps: int, deterministic: bool = False):
    """Jitted (params, pools [N, 1, C], key) -> (rows [N, T], valid [N, T]).

    rows are replay rows (normalised context); valid marks the rows up to and including
    each env's first is_last (the episode).
    """
    policy = rollout.agent_policy(env, agent, deterministic)
    step = rollout.make_step(env, policy)

    def collect(params, pools: Array, key: Array):
        k_reset, k_loop = jax.random.split(key)
        act0 = rollout.initial(env, policy, params, k_reset, pools)
        out = rollout.run_episodes(step, params, act0, k_loop, steps, record=True)
        return jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), (out.rows, out.valid))

    return jax.jit(collect)


def make_dream(wm, post_steps: int):
    """Jitted (wm params, rows [B, T] with normalised conditioning c, key) -> [B, T].

    Returns {"image" [B, T, 64, 64, 3] | "obs" [B, T, O] (+ "context"), "cont" [B, T]};
    rows t < post_steps are posterior states, the rest imagined from the last posterior.
    """
    P = post_steps

    def dream(params, rows: Transition, key: Array) -> dict[str, Array]:
        k_post, k_imag = jax.random.split(key)
        B, T = rows.is_first.shape
        post = wm.observe(params, jax.tree.map(lambda x: x[:, :P], rows), k_post)
        start = jax.tree.map(lambda x: x[:, -1], post)
        ctx = rows.context[:, 0]
        # The step into o_t consumes a_{t-1}: rows P-1 .. T-2 (the authors' report code
        # fed a_t, a one-step offset we do not reproduce).
        actions = jnp.swapaxes(rows.action[:, P - 1 : T - 1], 0, 1)
        imag = wm.imagine_with_actions(params, start, actions, ctx, k_imag)  # [H, B]
        cat = lambda p, i: jnp.concatenate([p, jnp.swapaxes(i, 0, 1)], 1)
        states = jax.tree.map(cat, post, imag)
        c = jnp.broadcast_to(ctx[:, None], (B, T, ctx.shape[-1]))
        out = wm.decode(params, states, c)
        out["cont"] = wm.cont(params, states, c)
        return out

    return jax.jit(dream)


def dream_batch(env, agent, params, plan: Plan, key: Array, deterministic=False):
    """Collect [F*E, T] episodes, dream pair i's episode e at row i*E+e -> host arrays.

    Returns (rows [F*E, T] with normalised context, valid [F*E, T], decoded [pairs*E, T]).
    """
    E = plan.episodes
    collect = make_collect(env, agent, plan.steps, deterministic)
    pools = jnp.repeat(jnp.asarray(plan.factual), E, axis=0)[:, None, :]  # [F*E, 1, C]
    rows, valid = collect(params, pools, jax.random.fold_in(key, 0))
    src = np.asarray([f * E + e for f, _ in plan.pairs for e in range(E)])
    cond = np.asarray([k for _, k in plan.pairs for _ in range(E)])
    ctx = env.contexts.normalize(jnp.asarray(plan.conds))[cond]
    batch = jax.tree.map(lambda x: x[src], rows)
    batch = batch._replace(context=jnp.broadcast_to(ctx[:, None], batch.context.shape))
    dream = make_dream(agent.wm, plan.post_steps)
    dec = dream(params.wm, batch, jax.random.fold_in(key, 1))
    return jax.device_get((rows, valid, dec))
