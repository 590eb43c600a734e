"""Zero-shot evaluation: agents x contexts x episodes as one jitted, vmapped program."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from envs.base import Env
from mjx_dreamer import rollout
from mjx_dreamer.agent import Agent, AgentParams
from mjx_dreamer.sharding import over_agents

Array = jax.Array


class EvalOut(NamedTuple):
    returns: Array  # [G, K, E] f32 episode returns (G agents, K contexts, E episodes)
    lengths: Array  # [G, K, E] i32 episode lengths (env steps after the reset row)


class EvalCarry(NamedTuple):
    """The evaluation scan's carry (leaves [N, ...], N = K * E envs)."""

    act: rollout.ActCarry
    done: Array  # [N] bool: the env's episode has ended
    returns: Array  # [N] f32 return of the ended episode (0 until then)
    lengths: Array  # [N] i32 its length
    key: Array  # PRNG key of the loop


def make_evaluate(
    env: Env,
    agent: Agent,
    episodes: int,
    deterministic: bool = False,
    random_policy: bool = False,
    steps: int | None = None,
    mesh=None,
):
    """Build jitted evaluate(params[G], contexts[G, K, C], keys[G, 2]) -> EvalOut.

    `steps` caps the scan (default: the whole episode); unfinished episodes report 0.
    `mesh` (sharding.agent_mesh) splits the agents over devices.
    """
    # The reset row is given; episode_length steps reach the time limit.
    steps = steps or env.episode_length
    step = rollout.make_step(env, agent, random_policy, deterministic)

    def one_agent(params: AgentParams, contexts: Array, key: Array) -> EvalOut:
        k_reset, k_loop = jax.random.split(key)
        num_contexts = contexts.shape[0]
        # Each env's pool is its single fixed context: [K*E, 1, C].
        pools = jnp.repeat(contexts, episodes, axis=0)[:, None, :]
        n = pools.shape[0]

        def body(c: EvalCarry, _) -> tuple[EvalCarry, None]:
            key, k_act = jax.random.split(c.key)
            act, _ = step(params, c.act, k_act)
            st = act.env_state
            # Mask each episode after its first is_last (the env would reset next).
            finish = st.is_last & ~c.done
            return EvalCarry(
                act=act,
                done=c.done | st.is_last,
                returns=jnp.where(finish, st.ep_return, c.returns),
                lengths=jnp.where(finish, st.t, c.lengths),
                key=key,
            ), None

        init = EvalCarry(
            act=rollout.initial(env, agent, params, k_reset, pools),
            done=jnp.zeros((n,), bool),
            returns=jnp.zeros((n,), jnp.float32),
            lengths=jnp.zeros((n,), jnp.int32),
            key=k_loop,
        )
        out, _ = jax.lax.scan(body, init, None, steps)
        shape = (num_contexts, episodes)
        return EvalOut(out.returns.reshape(shape), out.lengths.reshape(shape))

    return over_agents(one_agent, mesh)
