"""One acting step, shared by training, evaluation and dreams: act, store, step the envs."""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from envs.base import Env, EnvState
from mjx_dreamer.agent.dreamer import Agent, PolicyCarry
from mjx_dreamer.agent.transition import Transition

Array = jax.Array


class ActCarry(NamedTuple):
    """What acting carries from one env step to the next (leaves [N, ...])."""

    env_state: EnvState  # the row the policy acts on
    policy: PolicyCarry  # last posterior and previous action


def initial(env: Env, agent: Agent, params, key: Array, pools: Array) -> ActCarry:
    """Reset N envs (key, pools [N, P, C]) and the policy's carry -> ActCarry [N]."""
    n = pools.shape[0]
    env_state = jax.vmap(env.reset)(jax.random.split(key, n), pools)
    return ActCarry(env_state, agent.initial_carry(params, n))


def make_step(
    env: Env, agent: Agent, random_policy: bool = False, deterministic: bool = False
) -> Callable:
    """Build step(params, carry [N], key) -> (carry [N], row [N]) for one env step.

    The policy is the agent's (sampled, or its mode if ``deterministic``) or uniform
    random (``random_policy``: the carry's policy part stays as it is). ``row`` is the
    replay row of the state acted on, with the action taken and the *normalised* context;
    the envs then step with that action.
    """
    normalize = env.contexts.normalize
    step_all = jax.vmap(env.step)

    def step(params, carry: ActCarry, key: Array) -> tuple[ActCarry, Transition]:
        st = carry.env_state
        n = st.is_first.shape[0]
        context = normalize(st.context)
        if random_policy:
            policy, action = carry.policy, agent.random_action(key, n)
        else:
            policy, action = agent.act(
                params,
                carry.policy,
                *(st.obs, st.image, context, st.is_first, key, deterministic),
            )
        # DreamerV3 stores a zero action on is_last rows; the env resets next and
        # ignores it, and the policy carry keeps the action it chose.
        action = jnp.where(st.is_last[:, None], 0.0, action)
        row = Transition(
            obs=st.obs,
            image=st.image,
            action=action,
            reward=st.reward,
            is_first=st.is_first,
            is_last=st.is_last,
            is_terminal=st.is_terminal,
            context=context,
        )
        return ActCarry(step_all(st, action), policy), row

    return step
