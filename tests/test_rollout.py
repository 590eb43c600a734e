"""The one acting step and episode engine (mjx_dreamer/loop/rollout.py) on CartPole with a
debug agent (CPU)."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from mjx_dreamer import config as C
from mjx_dreamer.agent.dreamer import acting_params
from mjx_dreamer.loop import rollout
from mjx_dreamer.loop.dream import make_collect
from mjx_dreamer.loop.evaluate import make_evaluate
from mjx_dreamer.run.agents import build_agent

STEPS, EPISODES = 40, 2


@functools.cache
def setup():
    """(env, agent, params [G=2]) of an untrained crssm debug agent on CartPole."""
    cfg = C.parse(["env=cartpole", "model=debug", "mode=crssm"])
    env = envs.make("cartpole")
    agent = build_agent(cfg, env)
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    params = jax.jit(jax.vmap(lambda k: acting_params(agent.init(k))))(keys)
    return env, agent, params


def _contexts(env):
    grid = np.asarray(env.contexts.grid()[0][::20], np.float32)  # 5 contexts
    return np.broadcast_to(grid, (2, *grid.shape))


def reference_evaluate(env, agent, episodes, deterministic, random_policy, steps):
    """The evaluation loop as written before the shared step (its bare 6-tuple carry)."""
    normalize = env.contexts.normalize

    def one_agent(state, contexts, key):
        k_reset, k_loop = jax.random.split(key)
        pools = jnp.repeat(contexts, episodes, axis=0)[:, None, :]
        n = pools.shape[0]
        env_state = jax.vmap(env.reset)(jax.random.split(k_reset, n), pools)
        carry = agent.initial_carry(state, n)

        def body(c, _):
            st, pc, done, ret, length, key = c
            key, k_act = jax.random.split(key)
            if random_policy:
                action = agent.random_action(k_act, n)
            else:
                pc, action = agent.act(
                    *(state, pc, st.obs, st.image, normalize(st.context)),
                    *(st.is_first, k_act, deterministic),
                )
            st = jax.vmap(env.step)(st, action)
            finish = st.is_last & ~done
            ret = jnp.where(finish, st.ep_return, ret)
            length = jnp.where(finish, st.t, length)
            return (st, pc, done | st.is_last, ret, length, key), None

        zeros = jnp.zeros((n,), jnp.float32)
        init = (
            env_state,
            carry,
            jnp.zeros((n,), bool),
            zeros,
            jnp.zeros((n,), jnp.int32),
            k_loop,
        )
        (_, _, _, ret, length, _), _ = jax.lax.scan(body, init, None, steps)
        return ret.reshape(-1, episodes), length.reshape(-1, episodes)

    return jax.jit(jax.vmap(one_agent))


@pytest.mark.parametrize(
    "deterministic,random_policy",
    [
        # All three under pytest -m slow (CI runs them): the step itself is checked
        # by test_step_row_is_the_replay_row.
        pytest.param(False, False, marks=pytest.mark.slow),
        pytest.param(True, False, marks=pytest.mark.slow),
        pytest.param(False, True, marks=pytest.mark.slow),
    ],
)
def test_shared_step_reproduces_the_old_evaluation(deterministic, random_policy):
    env, agent, params = setup()
    contexts = _contexts(env)
    keys = jax.random.split(jax.random.PRNGKey(7), 2)
    args = (env, agent, EPISODES, deterministic, random_policy, STEPS)
    want = jax.device_get(reference_evaluate(*args)(params, contexts, keys))
    got = make_evaluate(*args)(params, contexts, keys)
    np.testing.assert_array_equal(got.returns, want[0])
    np.testing.assert_array_equal(got.lengths, want[1])
    assert (np.asarray(got.lengths) > 0).any()  # some episodes ended within STEPS


def test_step_row_is_the_replay_row():
    env, agent, params = setup()
    one = jax.tree.map(lambda x: x[0], params)
    space = env.contexts
    pools = jnp.asarray(_contexts(env)[0][:2]).repeat(3, 0)[:, None, :]  # [6, 1, C]
    # Jitted: op by op, the MJX reset alone takes about a minute on 2 cores.
    policy = rollout.agent_policy(env, agent)
    initial = jax.jit(functools.partial(rollout.initial, env, policy))
    carry = initial(one, jax.random.PRNGKey(1), pools)
    step = jax.jit(rollout.make_step(env, policy))
    # An env on its last row: its action is stored as zero, the carry keeps the chosen one.
    st = carry.env_state
    carry = carry._replace(env_state=st.replace(is_last=st.is_last.at[0].set(True)))
    nxt, row = step(one, carry, jax.random.PRNGKey(2))
    np.testing.assert_allclose(row.context, space.normalize(pools[:, 0]), atol=1e-6)
    np.testing.assert_array_equal(row.obs, carry.env_state.obs)
    assert float(jnp.abs(row.action[0]).sum()) == 0.0
    assert float(nxt.policy.prev_action[0].sum()) == 1.0  # one-hot, not zeroed
    np.testing.assert_array_equal(row.action[1:], nxt.policy.prev_action[1:])
    assert bool(nxt.env_state.is_first[0]) and not bool(
        nxt.env_state.is_first[1:].any()
    )
    # The random policy leaves the policy carry as it was.
    rand = jax.jit(rollout.make_step(env, rollout.random_policy(agent)))
    same, _ = rand(one, carry, jax.random.PRNGKey(3))
    for a, b in zip(
        jax.tree.leaves(same.policy), jax.tree.leaves(carry.policy), strict=True
    ):
        np.testing.assert_array_equal(a, b)


def test_dream_collection_rows_hold_the_normalised_context():
    env, agent, params = setup()
    one = jax.tree.map(lambda x: x[0], params)
    pools = jnp.asarray(_contexts(env)[0][:3])[:, None, :]
    rows, valid = make_collect(env, agent, 12)(one, pools, jax.random.PRNGKey(4))
    want = env.contexts.normalize(pools[:, 0])[:, None, :]
    np.testing.assert_allclose(
        rows.context, np.broadcast_to(want, rows.context.shape), atol=1e-6
    )
    assert bool(valid[:, 0].all()) and bool(rows.is_first[:, 0].all())
