"""Acting: one Policy protocol, the one acting step and the one episode engine.

A ``Policy`` is what chooses actions: the trained agent with the context given
(``agent_policy``), the same agent inferring the context from the episode
(loop/infer.py's ``inferred_policy``) or the uniform random policy (``random_policy``).
``make_step`` acts, builds the replay row and steps the envs, whatever the policy;
training, evaluation, inference and dreams all step through it, and evaluation,
inference and dreams run their episodes with ``run_episodes``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from envs.base import Env, EnvState
from mjx_dreamer.agent.dreamer import Agent
from mjx_dreamer.agent.transition import Transition

Array = jax.Array


class Policy(NamedTuple):
    """How actions are chosen; ``extra`` is what the policy reads besides the agent's
    parameters (the candidate contexts of an inferred policy; None otherwise)."""

    init: Callable  # (params, extra, n) -> carry [n]
    act: Callable  # (params, extra, carry [N], env state [N], key) -> (carry, action [N, A])


def agent_policy(env: Env, agent: Agent, deterministic: bool = False) -> Policy:
    """The agent acting on the env's true context (sampled, or its mode)."""
    normalize = env.contexts.normalize

    def init(params, extra, n: int):
        del extra
        return agent.initial_carry(params, n)

    def act(params, extra, carry, st: EnvState, key: Array):
        del extra
        return agent.act(
            params,
            carry,
            *(st.obs, st.image, normalize(st.context), st.is_first, key, deterministic),
        )

    return Policy(init, act)


def random_policy(agent: Agent) -> Policy:
    """Uniform random actions; the agent's carry is kept (unread) so that every policy
    of an agent has the same carry shapes."""

    def init(params, extra, n: int):
        del extra
        return agent.initial_carry(params, n)

    def act(params, extra, carry, st: EnvState, key: Array):
        del params, extra
        return carry, agent.random_action(key, st.is_first.shape[0])

    return Policy(init, act)


class ActCarry(NamedTuple):
    """What acting carries from one env step to the next (leaves [N, ...])."""

    env_state: EnvState  # the row the policy acts on
    policy: Any  # the policy's carry (the agent's PolicyCarry for agent/random)


def initial(
    env: Env, policy: Policy, params, key: Array, pools: Array, extra=None
) -> ActCarry:
    """Reset N envs (key, pools [N, P, C]) and the policy's carry -> ActCarry [N]."""
    n = pools.shape[0]
    env_state = jax.vmap(env.reset)(jax.random.split(key, n), pools)
    return ActCarry(env_state, policy.init(params, extra, n))


def make_step(env: Env, policy: Policy) -> Callable:
    """Build step(params, carry [N], key, extra=None) -> (carry [N], row [N]).

    ``row`` is the replay row of the state acted on, with the action taken and the
    *normalised* context; the envs then step with that action.
    """
    normalize = env.contexts.normalize
    step_all = jax.vmap(env.step)

    def step(params, carry: ActCarry, key: Array, extra=None):
        st = carry.env_state
        pc, action = policy.act(params, extra, carry.policy, st, key)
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
            context=normalize(st.context),
        )
        return ActCarry(step_all(st, action), pc), row

    return step


class EpisodeCarry(NamedTuple):
    """The episode engine's carry (leaves [N, ...])."""

    act: ActCarry
    done: Array  # [N] bool: the env's first episode has ended
    returns: Array  # [N] f32 return of the ended episode (0 until then)
    lengths: Array  # [N] i32 its length
    key: Array  # PRNG key of the loop (chained keys)
    t: Array  # [] i32 steps taken


class Episodes(NamedTuple):
    """What run_episodes returns."""

    returns: Array  # [N] f32 return of each env's first episode (0: not ended)
    lengths: Array  # [N] i32 its length (env steps after the reset row)
    act: ActCarry  # the last acting carry (an inferred policy's records)
    rows: Any = None  # record=True: Transition [T, N] of every step
    valid: Any = None  # record=True: [T, N] bool, rows up to each first is_last row


def run_episodes(
    step: Callable,
    params,
    act0: ActCarry,
    key: Array,
    steps: int,
    extra=None,
    early_stop: bool = True,
    record: bool = False,
) -> Episodes:
    """Run N envs from act0 until each first episode ends or ``steps`` steps pass.

    Keys: with ``record`` (collecting whole episodes) the T step keys are split from
    ``key`` at once and scanned over, and every step's row is kept; otherwise each step
    splits its key from the carried one, which lets the loop stop as soon as every
    episode has ended (``early_stop``: later steps change no return or length, and a weak
    agent's episodes end long before the time limit); without it all steps run (a policy
    that records at fixed steps needs them).
    """
    n = act0.env_state.is_first.shape[0]

    def advance(c: EpisodeCarry, act: ActCarry, key: Array) -> EpisodeCarry:
        st = act.env_state
        finish = st.is_last & ~c.done  # each env's first is_last (it resets next)
        return EpisodeCarry(
            act=act,
            done=c.done | st.is_last,
            returns=jnp.where(finish, st.ep_return, c.returns),
            lengths=jnp.where(finish, st.t, c.lengths),
            key=key,
            t=c.t + 1,
        )

    init = EpisodeCarry(
        act=act0,
        done=jnp.zeros((n,), bool),
        returns=jnp.zeros((n,), jnp.float32),
        lengths=jnp.zeros((n,), jnp.int32),
        key=key,
        t=jnp.zeros((), jnp.int32),
    )
    if record:

        def body_rec(c: EpisodeCarry, k: Array):
            act, row = step(params, c.act, k, extra)
            return advance(c, act, c.key), row

        out, rows = jax.lax.scan(body_rec, init, jax.random.split(key, steps))
        # A row is valid up to and including its env's first is_last row.
        last = rows.is_last.astype(jnp.int32)
        valid = (jnp.cumsum(last, 0) - last) == 0
        return Episodes(out.returns, out.lengths, out.act, rows, valid)

    def body(c: EpisodeCarry) -> EpisodeCarry:
        key, k_act = jax.random.split(c.key)
        act, _ = step(params, c.act, k_act, extra)
        return advance(c, act, key)

    if early_stop:
        out = jax.lax.while_loop(lambda c: (c.t < steps) & ~c.done.all(), body, init)
    else:
        out, _ = jax.lax.scan(lambda c, _: (body(c), None), init, None, steps)
    return Episodes(out.returns, out.lengths, out.act)
