"""Zero-shot evaluation: agents x contexts x episodes as one jitted, vmapped program."""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from envs.base import Env
from mjx_dreamer.agent.dreamer import Agent, AgentParams
from mjx_dreamer.loop import rollout
from mjx_dreamer.run.sharding import over_agents

Array = jax.Array


class EvalOut(NamedTuple):
    returns: Array  # [G, K, E] f32 episode returns (G agents, K contexts, E episodes)
    lengths: Array  # [G, K, E] i32 episode lengths (env steps after the reset row)
    estimates: Any = (
        None  # infer.EstimateRecord [G, K, E, ...] with an inferred context
    )


class EvalCarry(NamedTuple):
    """The evaluation scan's carry (leaves [N, ...], N = K * E envs)."""

    act: rollout.ActCarry
    done: Array  # [N] bool: the env's episode has ended
    returns: Array  # [N] f32 return of the ended episode (0 until then)
    lengths: Array  # [N] i32 its length
    key: Array  # PRNG key of the loop
    t: Array  # [] i32 steps taken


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
    (infer.InferredPolicy) acts with the context inferred from the episode instead of
    the true one: then evaluate(..., candidates[G, M, C]) also returns the estimates.
    """
    # The reset row is given; episode_length steps reach the time limit.
    steps = steps or env.episode_length
    step = rollout.make_step(env, agent, random_policy, deterministic)
    step_all = jax.vmap(env.step)

    def inferred_step(params, cands, carry: rollout.ActCarry, key):
        """The acting step with the context estimated from the episode so far."""
        st = carry.env_state
        pc, action = infer.act(params, cands, carry.policy, st, key, deterministic)
        # As rollout's step: a zero action on is_last rows (the env resets next).
        action = jnp.where(st.is_last[:, None], 0.0, action)
        return rollout.ActCarry(step_all(st, action), pc)

    def one_agent(params: AgentParams, contexts: Array, key: Array, cands=None):
        k_reset, k_loop = jax.random.split(key)
        num_contexts = contexts.shape[0]
        # Each env's pool is its single fixed context: [K*E, 1, C].
        pools = jnp.repeat(contexts, episodes, axis=0)[:, None, :]
        n = pools.shape[0]

        def body(c: EvalCarry, _) -> tuple[EvalCarry, None]:
            key, k_act = jax.random.split(c.key)
            if infer is None:
                act, _ = step(params, c.act, k_act)
            else:
                act = inferred_step(params, cands, c.act, k_act)
            st = act.env_state
            # Mask each episode after its first is_last (the env would reset next).
            finish = st.is_last & ~c.done
            return EvalCarry(
                act=act,
                done=c.done | st.is_last,
                returns=jnp.where(finish, st.ep_return, c.returns),
                lengths=jnp.where(finish, st.t, c.lengths),
                key=key,
                t=c.t + 1,
            ), None

        act0 = rollout.initial(env, agent, params, k_reset, pools)
        if infer is not None:
            act0 = act0._replace(policy=infer.init(params, cands, n))
        init = EvalCarry(
            act=act0,
            done=jnp.zeros((n,), bool),
            returns=jnp.zeros((n,), jnp.float32),
            lengths=jnp.zeros((n,), jnp.int32),
            key=k_loop,
            t=jnp.zeros((), jnp.int32),
        )
        if infer is None:
            # Stop once every episode has ended: later steps change no return or
            # length, and a weak agent's episodes end long before the time limit.
            out = jax.lax.while_loop(
                lambda c: (c.t < steps) & ~c.done.all(),
                lambda c: body(c, None)[0],
                init,
            )
        else:  # the estimates are recorded at fixed steps: run them all
            out, _ = jax.lax.scan(body, init, None, steps)
        shape = (num_contexts, episodes)
        est = None
        if infer is not None:
            rec = out.act.policy.record
            est = jax.tree.map(lambda x: x.reshape(shape + x.shape[1:]), rec)
        return EvalOut(out.returns.reshape(shape), out.lengths.reshape(shape), est)

    return over_agents(one_agent, mesh)
