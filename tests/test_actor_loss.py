"""The actor loss reuses the rollout's policy outputs: same loss and gradient as recomputing.

The reference below is the textbook form (docs/method.md 5): heads on every imagined
state, the actor run again on sg(s_k) for the entropy term (and for log pi in the
discrete case). Debug preset, CPU.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_agent import SIZES, C, assert_trees_close, perturbed, random_batch

from mjx_dreamer.agent import behavior as B
from mjx_dreamer.agent import dists
from mjx_dreamer.agent.dreamer import make_agent
from mjx_dreamer.config import parse

sg = jax.lax.stop_gradient


def reference_actor_loss(cfg, agent, actor, wm_p, critic, start, ctx, n0, key, disc):
    """-> loss of the recomputing form (imagine, heads on all of s_0..s_H, pi again)."""
    wm, beh, m = agent.wm, agent.behavior, cfg.model
    H, gamma = m.horizon, m.discount
    roll = sg(actor) if disc else actor

    def act(state, k):
        feat = sg(wm.features(state, ctx))
        return dists.action_sample(beh.policy(roll, feat), k)

    states, actions = wm.imagine(wm_p, start, act, ctx, H, key)
    c = jnp.broadcast_to(ctx, (H + 1,) + ctx.shape)
    reward = wm.reward(wm_p, states, c)
    cont = wm.cont(wm_p, states, c).at[0].set(n0)
    weight = B.return_weights(cont, gamma)
    val = beh.value(critic, wm.features(states, c))
    ret = B.lambda_return(reward, cont, val, gamma, m.lam)
    lo, hi = B.retnorm_update(
        jnp.zeros(()), jnp.zeros(()), ret, m.retnorm_decay, m.retnorm_lo, m.retnorm_hi
    )
    adv = (ret - val[:-1]) / B.retnorm_scale(lo, hi, m.retnorm_limit)
    dist = beh.policy(actor, sg(wm.features(states, c))[:-1])
    if disc:
        pg = -dists.action_log_prob(dist, sg(actions[:-1])) * sg(adv)
    else:
        pg = -adv
    ent = dists.action_entropy(dist)
    return (sg(weight[:-1]) * (pg - m.actor_entropy * ent)).mean()


@pytest.mark.parametrize(
    "space", ["continuous", pytest.param("discrete", marks=pytest.mark.slow)]
)  # discrete: its actor loss is the recomputing form; pytest -m slow (CI runs it)
def test_actor_loss_and_gradient_match_the_recomputing_form(space):
    # A large entropy scale, so that the entropy term is visible in loss and gradient.
    cfg = parse(["model=debug", "mode=crssm", "model.actor_entropy=0.5"])
    n_obs, A = SIZES[space]
    disc = space == "discrete"
    agent = make_agent(cfg.model, cfg.mode, n_obs, A, disc, False, C)
    state = perturbed(agent.init(jax.random.PRNGKey(0)), jax.random.PRNGKey(1))
    batch = random_batch(jax.random.PRNGKey(2), cfg, space)
    post = agent.wm.observe(state.wm, batch, jax.random.PRNGKey(3))
    flat = lambda x: sg(x).reshape((-1,) + x.shape[2:])
    start, ctx = jax.tree.map(flat, post), flat(batch.context)
    n0 = 1.0 - flat(batch.is_terminal).astype(jnp.float32)
    key = jax.random.PRNGKey(4)
    zero = jnp.zeros(())

    def ours(actor):
        loss, aux = agent.behavior.actor_loss(
            actor, state.wm, state.critic, start, ctx, n0, zero, zero, key
        )
        return loss, aux[4]

    def ref(actor):
        return reference_actor_loss(
            cfg, agent, actor, state.wm, state.critic, start, ctx, n0, key, disc
        )

    (loss, metrics), grads = jax.jit(jax.value_and_grad(ours, has_aux=True))(
        state.actor
    )
    ref_loss, ref_grads = jax.jit(jax.value_and_grad(ref))(state.actor)
    assert np.isfinite(float(loss)) and abs(float(ref_loss)) > 0
    np.testing.assert_allclose(float(loss), float(ref_loss), rtol=1e-5, atol=1e-6)
    scale = max(float(jnp.abs(g).max()) for g in jax.tree.leaves(ref_grads))
    assert scale > 0
    assert_trees_close(
        jax.tree.map(lambda g: g / scale, grads),
        jax.tree.map(lambda g: g / scale, ref_grads),
        1e-4,
    )
    assert np.isfinite(float(metrics["actor/ent"]))


def test_actor_critic_loss_gives_the_two_separate_gradients():
    # The update's one gradient over (actor, critic), whose critic runs once over the
    # rollout, against actor_loss's gradient (actor) and critic_loss's (critic).
    cfg = parse(["model=debug", "mode=crssm"])
    n_obs, A = SIZES["continuous"]
    agent = make_agent(cfg.model, cfg.mode, n_obs, A, False, False, C)
    beh = agent.behavior
    state = perturbed(agent.init(jax.random.PRNGKey(0)), jax.random.PRNGKey(1))
    # a slow critic unlike the fast one, so that its regulariser term is not trivial
    slow = perturbed(state, jax.random.PRNGKey(5)).critic
    batch = random_batch(jax.random.PRNGKey(2), cfg, "continuous")
    post = agent.wm.observe(state.wm, batch, jax.random.PRNGKey(3))
    flat = lambda x: sg(x).reshape((-1,) + x.shape[2:])
    start, ctx = jax.tree.map(flat, post), flat(batch.context)
    n0 = 1.0 - flat(batch.is_terminal).astype(jnp.float32)
    args = (start, ctx, n0, jnp.zeros(()), jnp.zeros(()), jax.random.PRNGKey(4))

    @jax.jit
    def separate(actor, critic):
        a_grad = jax.value_and_grad(beh.actor_loss, has_aux=True)
        (a_loss, (traj, ret, *_)), ga = a_grad(actor, state.wm, critic, *args)
        c_loss, gc = jax.value_and_grad(
            lambda c: beh.critic_loss(c, slow, traj, ret)[0]
        )(critic)
        return a_loss + c_loss, ga, gc

    @jax.jit
    def joint(actor, critic):
        f = jax.value_and_grad(beh.actor_critic_loss, has_aux=True)
        (loss, _), (ga, gc) = f((actor, critic), state.wm, slow, *args)
        return loss, ga, gc

    loss, ga, gc = joint(state.actor, state.critic)
    ref_loss, ref_ga, ref_gc = separate(state.actor, state.critic)
    np.testing.assert_allclose(float(loss), float(ref_loss), rtol=1e-5)
    for g, ref in ((ga, ref_ga), (gc, ref_gc)):
        assert_trees_close(*_scaled(g, ref), 1e-5)


def _scaled(a, b):
    """Both gradient trees divided by b's largest entry (which must be non-zero)."""
    scale = max(float(jnp.abs(v).max()) for v in jax.tree.leaves(b))
    assert scale > 0
    return (jax.tree.map(lambda v: v / scale, t) for t in (a, b))
