"""Zero-shot evaluation: agents x contexts x episodes as one jitted, vmapped program."""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from envs.base import Env
from mjx_dreamer.agent import Agent, AgentState
from mjx_dreamer.sharding import over_agents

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
    """Build jitted evaluate(states[G], contexts[G, K, C], keys[G, 2]) -> EvalOut.

    `steps` caps the scan (default: the whole episode); unfinished episodes report 0.
    `mesh` (sharding.agent_mesh) splits the agents over devices. `infer`
    (infer.InferredPolicy) acts with the context inferred from the episode instead of
    the true one: then evaluate(..., candidates[G, M, C]) also returns the estimates.
    """
    # The reset row is given; episode_length steps reach the time limit.
    steps = steps or env.episode_length
    normalize = env.contexts.normalize

    def one_agent(
        state: AgentState, contexts: Array, key: Array, cands=None
    ) -> EvalOut:
        k_reset, k_loop = jax.random.split(key)
        num_contexts = contexts.shape[0]
        # Each env's pool is its single fixed context: [K*E, 1, C].
        pools = jnp.repeat(contexts, episodes, axis=0)[:, None, :]
        n = pools.shape[0]
        env_state = jax.vmap(env.reset)(jax.random.split(k_reset, n), pools)
        if infer is None:
            carry = agent.initial_carry(state, n)
        else:
            carry = infer.init(state, cands, n)
        zeros = jnp.zeros((n,), jnp.float32)
        done0 = jnp.zeros((n,), bool)

        def body(c, _):
            st, pc, done, ret, length, key = c
            key, k_act = jax.random.split(key)
            if random_policy:
                action = agent.random_action(k_act, n)
            elif infer is not None:
                pc, action = infer.act(state, cands, pc, st, k_act, deterministic)
            else:
                pc, action = agent.act(
                    state,
                    pc,
                    st.obs,
                    st.image,
                    normalize(st.context),
                    st.is_first,
                    k_act,
                    deterministic,
                )
            st = jax.vmap(env.step)(st, action)
            # Mask each episode after its first is_last (the env would reset next).
            finish = st.is_last & ~done
            ret = jnp.where(finish, st.ep_return, ret)
            length = jnp.where(finish, st.t, length)
            return (st, pc, done | st.is_last, ret, length, key), None

        init = (env_state, carry, done0, zeros, jnp.zeros((n,), jnp.int32), k_loop)
        (_, pc, _, ret, length, _), _ = jax.lax.scan(body, init, None, steps)
        shape = (num_contexts, episodes)
        est = None
        if infer is not None:
            est = jax.tree.map(lambda x: x.reshape(shape + x.shape[1:]), pc.record)
        return EvalOut(ret.reshape(shape), length.reshape(shape), est)

    return over_agents(one_agent, mesh)
