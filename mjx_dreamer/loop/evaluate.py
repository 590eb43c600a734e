"""Zero-shot evaluation: agents x contexts x episodes as one jitted, vmapped program."""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from envs.base import Env
from mjx_dreamer.agent.dreamer import Agent, AgentParams
from mjx_dreamer.loop import rollout
from mjx_dreamer.loop.sharding import over_agents

Array = jax.Array


class EvalOut(NamedTuple):
    returns: Array  # [G, K, E] f32 episode returns (G agents, K contexts, E episodes)
    lengths: Array  # [G, K, E] i32 episode lengths (env steps after the reset row)
    estimates: Any = (
        None  # infer.EstimateRecord [G, K, E, ...] with an inferred context
    )


def make_evaluate(
    env: Env,
    agent: Agent,
    episodes: int,
    deterministic: bool = False,
    random_policy: bool = False,
    steps: int | None = None,
    mesh=None,
    infer=None,
):
    """Build jitted evaluate(params[G], contexts[G, K, C], keys[G, 2]) -> EvalOut.

    `steps` caps the loop (default: the whole episode), which ends early once every
    episode has ended; unfinished episodes report 0.
    `mesh` (sharding.agent_mesh) splits the agents over devices. `infer`
    (a loop/infer.py inferred Policy) acts with the context inferred from the episode
    instead of the true one: then evaluate(..., candidates[G, M, C]) also returns the
    estimates.
    """
    # The reset row is given; episode_length steps reach the time limit.
    steps = steps or env.episode_length
    if infer is not None:
        policy = infer
    elif random_policy:
        policy = rollout.random_policy(agent)
    else:
        policy = rollout.agent_policy(env, agent, deterministic)
    step = rollout.make_step(env, policy)

    def one_agent(params: AgentParams, contexts: Array, key: Array, cands=None):
        k_reset, k_loop = jax.random.split(key)
        num_contexts = contexts.shape[0]
        # Each env's pool is its single fixed context: [K*E, 1, C].
        pools = jnp.repeat(contexts, episodes, axis=0)[:, None, :]
        act0 = rollout.initial(env, policy, params, k_reset, pools, cands)
        # The inferred policy records its estimates at fixed steps: run them all.
        out = rollout.run_episodes(
            step, params, act0, k_loop, steps, cands, early_stop=infer is None
        )
        shape = (num_contexts, episodes)
        est = None
        if infer is not None:
            rec = out.act.policy.record
            est = jax.tree.map(lambda x: x.reshape(shape + x.shape[1:]), rec)
        return EvalOut(out.returns.reshape(shape), out.lengths.reshape(shape), est)

    return over_agents(one_agent, mesh)
