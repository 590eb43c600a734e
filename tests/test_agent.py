"""World model, RSSM, context modes and the full agent update on the debug preset (CPU).

Agents and jitted functions are cached per (mode, action space, pixels) so that each
distinct program compiles once for the whole module.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from mjx_dreamer.agent.dreamer import make_agent
from mjx_dreamer.agent.transition import Transition
from mjx_dreamer.config import parse

C = 2
SIZES = {"discrete": (4, 2), "continuous": (24, 6)}  # cartpole-like, walker-like


@functools.cache
def build(mode: str, space: str = "discrete", pixels: bool = False):
    """-> (cfg, agent, jitted update, jitted act) for model=debug.

    For pixels ``agent.init`` is replaced by its jitted version: eager flax init of
    the conv stacks takes about 30 s on the CPU (vector models init faster eagerly).
    """
    cfg = parse(["model=debug", f"mode={mode}"])
    n_obs, A = SIZES[space]
    agent = make_agent(cfg.model, cfg.mode, n_obs, A, space == "discrete", pixels, C)
    if pixels:
        agent = agent._replace(init=jax.jit(agent.init))
    return cfg, agent, jax.jit(agent.update), jax.jit(agent.act)


def random_batch(key, cfg, space="discrete", pixels=False, B=None, T=None):
    """A [B, T] window with episodes, terminals and a per-episode context."""
    n_obs, A = SIZES[space]
    B, T = B or cfg.train.batch, T or cfg.train.length
    ks = jax.random.split(key, 6)
    if space == "discrete":
        action = jax.nn.one_hot(jax.random.randint(ks[0], (B, T), 0, A), A)
    else:
        action = jax.random.normal(ks[0], (B, T, A))
    shape = (B, T, 64, 64, 3) if pixels else (B, T, 0)
    image = jax.random.randint(ks[1], shape, 0, 256).astype(jnp.uint8)
    is_first = jnp.zeros((B, T), bool).at[:, 0].set(True).at[:, T // 2].set(True)
    return Transition(
        obs=jax.random.normal(ks[2], (B, T, n_obs)),
        image=image,
        action=action,
        reward=jax.random.normal(ks[3], (B, T)),
        is_first=is_first,
        is_last=jnp.roll(is_first, -1, axis=1),
        is_terminal=jax.random.bernoulli(ks[4], 0.1, (B, T)),
        context=jax.random.uniform(ks[5], (B, 1, C), minval=-1, maxval=1)
        * jnp.ones((1, T, 1)),
    )


def perturbed(state, key, scale=0.3):
    """Noise on every parameter, so zero-initialised heads (reward, critic) are live."""
    leaves, tree = jax.tree.flatten((state.wm, state.actor, state.critic))
    keys = jax.random.split(key, len(leaves))
    leaves = [
        x + scale * jax.random.normal(k, x.shape)
        for x, k in zip(leaves, keys, strict=True)
    ]
    wm, actor, critic = jax.tree.unflatten(tree, leaves)
    return state.replace(wm=wm, actor=actor, critic=critic)


def assert_trees_close(a, b, atol):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_allclose(x, y, atol=atol, rtol=atol)


def test_wm_loss_decreases_and_concat_reconstructs_context():
    cfg, agent, _, _ = build("concat")
    wm = agent.wm
    batch = random_batch(jax.random.PRNGKey(0), cfg)
    tx = optax.chain(optax.clip_by_global_norm(1000.0), optax.adam(1e-4, eps=1e-8))

    @jax.jit
    def train(params, key):
        def step(carry, k):
            p, opt = carry
            grads, (_, metrics) = jax.grad(wm.loss, has_aux=True)(p, batch, k)
            upd, opt = tx.update(grads, opt, p)
            return (optax.apply_updates(p, upd), opt), metrics

        keys = jax.random.split(key, 80)
        _, metrics = jax.lax.scan(step, (params, tx.init(params)), keys)
        return metrics

    params = agent.init(jax.random.PRNGKey(1)).wm
    m = jax.tree.map(np.asarray, train(params, jax.random.PRNGKey(2)))
    first = {k: v[:5].mean() for k, v in m.items()}
    last = {k: v[-5:].mean() for k, v in m.items()}
    assert all(np.isfinite(v).all() for v in m.values())
    assert last["wm/loss"] < 0.85 * first["wm/loss"]
    for k in ("obs", "reward", "cont", "dyn"):
        assert last[f"wm/loss_{k}"] < first[f"wm/loss_{k}"], k
    # concat: the decoder has a trained context output.
    assert last["wm/loss_context"] < 0.7 * first["wm/loss_context"]
    post = wm.observe(params, batch, jax.random.PRNGKey(3))
    preds = wm.decode(params, post, batch.context)
    assert preds["obs"].shape == batch.obs.shape
    assert preds["context"].shape == batch.context.shape


@pytest.mark.slow  # an end-to-end check: pytest -m slow (CI runs it)
def test_observe_scan_equals_obs_step_loop():
    cfg, agent, _, _ = build("crssm")
    wm = agent.wm
    params = perturbed(agent.init(jax.random.PRNGKey(0)), jax.random.PRNGKey(1)).wm
    batch = random_batch(jax.random.PRNGKey(2), cfg)
    B, T = batch.is_first.shape
    key = jax.random.PRNGKey(3)
    post = jax.jit(wm.observe)(params, batch, key)
    assert post.deter.shape == (B, T, cfg.model.deter)
    assert post.stoch.shape == (B, T, cfg.model.stoch, cfg.model.classes)
    embed = wm.embed(params, batch.obs, batch.image, batch.context)
    prev_action = jnp.concatenate([0 * batch.action[:, :1], batch.action[:, :-1]], 1)
    obs_step = jax.jit(wm.obs_step)
    latent, keys = wm.initial(params, B), jax.random.split(key, T)
    for t in range(T):
        xs = (prev_action[:, t], embed[:, t], batch.is_first[:, t], batch.context[:, t])
        latent = obs_step(params, latent, *xs, keys[t])
        assert_trees_close(latent, jax.tree.map(lambda x, t=t: x[:, t], post), 1e-5)
    # An unrolled scan is the same computation, and so is the whole loss.
    cfg4 = parse(["model=debug", "mode=crssm", "model.scan_unroll=4"])
    wm4 = make_agent(cfg4.model, cfg4.mode, *SIZES["discrete"], True, False, C).wm
    assert_trees_close(post, jax.jit(wm4.observe)(params, batch, key), 1e-5)
    loss1, loss4 = (jax.jit(w.loss)(params, batch, key)[0] for w in (wm, wm4))
    np.testing.assert_allclose(loss1, loss4, rtol=1e-5)


def test_is_first_resets_to_learned_initial_state():
    cfg, agent, _, _ = build("crssm")
    wm, m = agent.wm, cfg.model
    params = perturbed(agent.init(jax.random.PRNGKey(0)), jax.random.PRNGKey(1)).wm
    B, (n_obs, A) = 3, SIZES["discrete"]
    init = wm.initial(params, B)
    w0 = params["rssm"]["initial"]
    np.testing.assert_allclose(
        init.deter, np.tanh(np.broadcast_to(w0, (B, m.deter))), rtol=1e-6
    )
    np.testing.assert_allclose(init.stoch.sum(-1), 1.0)
    np.testing.assert_allclose(init.logit, 0.0)
    ks = jax.random.split(jax.random.PRNGKey(2), 6)
    prev = init._replace(
        deter=jax.random.normal(ks[0], init.deter.shape),
        stoch=jax.nn.one_hot(
            jax.random.randint(ks[1], (B, m.stoch), 0, m.classes), m.classes
        ),
    )
    action = jax.random.normal(ks[2], (B, A))
    ctx = jax.random.normal(ks[3], (B, C))
    embed = wm.embed(
        params, jax.random.normal(ks[4], (B, n_obs)), jnp.zeros((B, 0)), ctx
    )
    ones, zeros = jnp.ones((B,), bool), jnp.zeros((B,), bool)
    reset = wm.obs_step(params, prev, action, embed, ones, ctx, ks[5])
    fresh = wm.obs_step(params, init, 0 * action, embed, zeros, ctx, ks[5])
    assert_trees_close(reset, fresh, 1e-6)
    kept = wm.obs_step(params, prev, action, embed, zeros, ctx, ks[5])
    assert np.abs(np.asarray(kept.deter - reset.deter)).max() > 1e-3


def _context_outputs(agent, state, context, key):
    """Outputs of every network under one context [B, C]; the heads read a fixed latent.

    The heads get the same latent whatever the context (not the prior, which reads the
    context in crssm), so a head differs between contexts only if it reads c itself.
    """
    wm, beh = agent.wm, agent.behavior
    B, (n_obs, A) = context.shape[0], SIZES["discrete"]
    ks = jax.random.split(key, 5)
    latent = wm.initial(state.wm, B)
    latent = latent._replace(
        deter=jax.random.normal(ks[0], latent.deter.shape),
        stoch=jax.nn.one_hot(
            jax.random.randint(
                ks[4], latent.stoch.shape[:-1], 0, latent.stoch.shape[-1]
            ),
            latent.stoch.shape[-1],
        ),
    )
    action = jax.nn.one_hot(jax.random.randint(ks[1], (B,), 0, A), A)
    prior = wm.img_step(state.wm, latent, action, context, ks[2])
    feat = wm.features(latent, context)
    obs = jax.random.normal(ks[3], (B, n_obs))
    return {
        "prior": prior,
        "decoder": wm.decode(state.wm, latent, context),
        "reward": wm.reward(state.wm, latent, context),
        # The logit, not the 0/1 mode: the mode rarely flips when the context changes.
        "cont_logit": wm.cont_logit(state.wm, latent, context),
        "actor": beh.policy(state.actor, feat).logits,
        "critic": beh.value(state.critic, feat),
        "encoder": wm.embed(state.wm, obs, jnp.zeros((B, 0)), context),
    }


@pytest.mark.parametrize("mode", ["default", "hidden", "concat", "crssm"])
def test_which_networks_read_the_context(mode):
    _, agent, _, _ = build(mode)
    state = perturbed(agent.init(jax.random.PRNGKey(0)), jax.random.PRNGKey(1))
    key = jax.random.PRNGKey(2)
    c1 = jnp.array([[-1.0, 0.5], [0.3, 1.0]])
    out1 = _context_outputs(agent, state, c1, key)
    out2 = _context_outputs(agent, state, -2.0 * c1 + 0.5, key)
    reads = {
        "default": set(),
        "hidden": set(),
        "concat": {"encoder", "decoder"},  # decoder: its extra context output only
        "crssm": {"prior", "decoder", "reward", "cont_logit", "actor", "critic"},
    }[mode]
    for name in out1:
        if name == "decoder" and mode == "concat":
            out1[name].pop("context"), out2[name].pop("context")
            name_reads = False
        else:
            name_reads = name in reads
        diff = max(
            float(np.abs(np.asarray(a) - np.asarray(b)).max())
            for a, b in zip(
                jax.tree.leaves(out1[name]), jax.tree.leaves(out2[name]), strict=True
            )
        )
        if name_reads:
            assert diff > 1e-4, (mode, name)
        else:
            assert diff == 0.0, (mode, name, diff)


SLOW = pytest.mark.slow  # the other variants: pytest -m slow (CI runs them)
CASES = [
    ("crssm", "discrete", False),
    pytest.param("hidden", "continuous", False, marks=SLOW),
    pytest.param("concat", "discrete", True, marks=SLOW),
]


@pytest.mark.parametrize("mode,space,pixels", CASES)
def test_update_runs(mode, space, pixels):
    cfg, agent, update, _ = build(mode, space, pixels)
    small = dict(B=2, T=8) if pixels else {}
    batch = random_batch(jax.random.PRNGKey(0), cfg, space, pixels, **small)
    state0 = agent.init(jax.random.PRNGKey(1))
    state1, m1 = update(state0, batch, jax.random.PRNGKey(2))
    state2, m2 = update(state1, batch, jax.random.PRNGKey(3))
    assert int(state2.updates) == 2
    rec = "image" if pixels else "obs"
    for k in (
        f"wm/loss_{rec}",
        "wm/loss",
        "wm/loss_dyn",
        "wm/loss_rep",
        "wm/loss_reward",
        "wm/loss_cont",
        "actor/loss",
        "actor/ent",
        "critic/loss",
        "ret/lo",
        "ret/hi",
    ):
        assert k in m2, k
    if mode == "concat":
        assert "wm/loss_context" in m2
    for metrics in (m1, m2):
        assert all(np.isfinite(float(v)) for v in metrics.values()), metrics
        assert all(np.shape(v) == () for v in metrics.values())
    for name in ("wm", "actor", "critic"):
        a, b = getattr(state0, name), getattr(state1, name)
        assert any(
            np.abs(np.asarray(x - y)).max() > 0
            for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True)
        ), name
    # The first update copies the critic into the slow critic; later ones mix 2%.
    assert_trees_close(state1.slow_critic, state1.critic, 0.0)
    mix = jax.tree.map(
        lambda s, d: 0.02 * s + 0.98 * d, state2.critic, state1.slow_critic
    )
    assert_trees_close(state2.slow_critic, mix, 1e-6)


@pytest.mark.parametrize("space", ["discrete", "continuous"])
def test_act(space):
    mode = "crssm" if space == "discrete" else "hidden"
    cfg, agent, _, _ = build(mode, space)
    n_obs, A = SIZES[space]
    act = jax.jit(agent.act, static_argnames="deterministic")
    state = agent.init(jax.random.PRNGKey(0))
    N = 5
    carry = agent.initial_carry(state, N)
    assert carry.prev_action.shape == (N, A)
    obs, ctx = jax.random.normal(jax.random.PRNGKey(1), (N, n_obs)), jnp.zeros((N, C))
    first = jnp.ones((N,), bool)
    for det in (False, True):
        carry2, action = act(
            state,
            carry,
            obs,
            jnp.zeros((N, 0), jnp.uint8),
            ctx,
            first,
            jax.random.PRNGKey(2),
            deterministic=det,
        )
        assert action.shape == (N, A)
        np.testing.assert_array_equal(carry2.prev_action, action)
        assert carry2.latent.deter.shape == (N, cfg.model.deter)
        if space == "discrete":
            assert set(np.asarray(action).ravel()) <= {0.0, 1.0}
            np.testing.assert_array_equal(np.asarray(action).sum(-1), 1.0)
    rand = agent.random_action(jax.random.PRNGKey(3), N)
    assert rand.shape == (N, A)
    if space == "discrete":
        np.testing.assert_array_equal(np.asarray(rand).sum(-1), 1.0)
    else:
        assert float(jnp.abs(rand).max()) <= 1.0


@pytest.mark.slow  # an end-to-end check: pytest -m slow (CI runs it)
def test_vmapped_update_matches_separate():
    cfg, agent, update, _ = build("crssm")
    keys = jax.random.split(jax.random.PRNGKey(7), 6)
    states = [agent.init(k) for k in keys[:2]]
    batches = [random_batch(k, cfg) for k in keys[2:4]]
    separate = [
        update(s, b, k) for s, b, k in zip(states, batches, keys[4:], strict=True)
    ]
    stack = lambda *xs: jnp.stack(xs)
    vstate, vmetrics = jax.jit(jax.vmap(agent.update))(
        jax.tree.map(stack, *states), jax.tree.map(stack, *batches), keys[4:]
    )
    for i, (s, metrics) in enumerate(separate):
        assert_trees_close(jax.tree.map(lambda x, i=i: x[i], vstate), s, 1e-5)
        for k, v in metrics.items():
            np.testing.assert_allclose(
                vmetrics[k][i], v, rtol=1e-5, atol=1e-6, err_msg=k
            )


@pytest.mark.slow  # an end-to-end check: pytest -m slow (CI runs it)
def test_bfloat16_compute_keeps_float32_params_and_the_same_losses():
    # docs/method.md 6.3: bf16 compute, f32 params; the GPU preset runs this way.
    cfg, agent, _, _ = build("crssm", "continuous")
    cfg16 = parse(["model=debug", "mode=crssm", "model.compute_dtype=bfloat16"])
    agent16 = make_agent(cfg16.model, cfg16.mode, *SIZES["continuous"], False, False, C)
    state = perturbed(agent.init(jax.random.PRNGKey(0)), jax.random.PRNGKey(1))
    batch = random_batch(jax.random.PRNGKey(2), cfg, "continuous")
    key = jax.random.PRNGKey(3)
    (l32, (_, m32)), (l16, (_, m16)) = (
        jax.jit(a.wm.loss)(state.wm, batch, key) for a in (agent, agent16)
    )
    np.testing.assert_allclose(l16, l32, rtol=0.03)
    assert float(l16) != float(l32)  # bf16 really ran: rounding moves the loss
    for k in ("wm/loss_obs", "wm/loss_reward", "wm/loss_cont"):
        np.testing.assert_allclose(m16[k], m32[k], rtol=0.05, err_msg=k)
    new, metrics = jax.jit(agent16.update)(state, batch, key)
    assert all(np.isfinite(np.asarray(v)).all() for v in metrics.values())
    for x in jax.tree.leaves((new.wm, new.actor, new.critic)):
        assert x.dtype == jnp.float32
    moved = [
        np.abs(np.asarray(a - b)).max()
        for a, b in zip(jax.tree.leaves(new.wm), jax.tree.leaves(state.wm), strict=True)
    ]
    assert max(moved) > 0


def test_world_model_loss_needs_a_scale_for_every_term():
    from mjx_dreamer.agent.world_model import weighted_loss

    losses = {"obs": jnp.ones((2, 3)), "dyn": 2.0 * jnp.ones((2, 3))}
    assert float(weighted_loss(losses, {"obs": 1.0, "dyn": 0.5})) == 2.0
    with pytest.raises(ValueError, match="do not match the scales"):
        weighted_loss(losses, {"dyn": 0.5})  # a missing scale is not taken as 1
    with pytest.raises(ValueError, match="do not match the scales"):
        weighted_loss(losses, {"obs": 1.0, "dyn": 0.5, "image": 1.0})


def test_posterior_from_embed_part_is_obs_out_of_concat():
    # The observe scan takes e W_e out of the recurrence (RSSM.embed_part); the
    # posterior must still be obs_out(concat[h, e]) -> obs_stats, as DreamerV3 has it.
    from mjx_dreamer.agent.rssm import RSSM, RSSMState

    rssm = RSSM(deter=16, hidden=8, stoch=4, classes=4, unimix=0.01, mode="crssm")
    B, E, ks = 5, 7, jax.random.split(jax.random.PRNGKey(0), 5)
    prev = RSSMState(
        jax.random.normal(ks[0], (B, 16)),
        jax.nn.one_hot(jax.random.randint(ks[1], (B, 4), 0, 4), 4),
        jnp.zeros((B, 4, 4)),
    )
    args = (prev, jnp.ones((B, 2)), jax.random.normal(ks[2], (B, E)))
    args += (jnp.zeros((B,), bool), jnp.ones((B, C)), ks[3])
    params = rssm.init(ks[4], *args)["params"]
    params = jax.tree.map(
        lambda p: p + 0.1 * jnp.cos(jnp.arange(p.size)).reshape(p.shape), params
    )
    post = rssm.apply({"params": params}, *args, method=RSSM.obs_step)

    def concat_form(m, deter, embed):
        x = m.obs_out(jnp.concatenate([deter, embed], -1))
        return m._logits(m.obs_stats(x))

    want = rssm.apply({"params": params}, post.deter, args[2], method=concat_form)
    np.testing.assert_allclose(post.logit, want, rtol=1e-5, atol=1e-6)
    # The embedding's share matters (the test is not blind to a dropped e W_e).
    other = rssm.apply({"params": params}, post.deter, 0 * args[2], method=concat_form)
    assert np.abs(np.asarray(other - want)).max() > 1e-2


def test_onehot_dense_gathers_what_the_matmul_computes():
    # nets.OneHotDense: z W of a one-hot block as row gathers; same parameter (name,
    # shape, init bits) as flax's Dense, same outputs and gradients.
    from mjx_dreamer.agent.nets import DenseLN

    D, S, K, X, U = 6, 3, 4, 2, 5
    ks = jax.random.split(jax.random.PRNGKey(0), 4)
    z = jax.nn.one_hot(jax.random.randint(ks[0], (7, S), 0, K), K)
    z = z.at[0, 1].set(0.0)  # an all-zero group (as the init's zero state)
    # Straight-through hot entries can be 1 -+ 1 ulp (sg(s) + p - sg(p)).
    z = (
        z.at[1]
        .multiply(jnp.nextafter(1.0, 2.0))
        .at[2]
        .multiply(jnp.nextafter(1.0, 0.0))
    )
    x = jnp.concatenate(
        [jax.random.normal(ks[1], (7, D)), z.reshape(7, -1), jnp.ones((7, X))], -1
    )
    dense, gather = DenseLN(U), DenseLN(U, onehot=(D, S, K))
    p_dense, p_gather = dense.init(ks[2], x), gather.init(ks[2], x)
    assert_trees_close(p_dense, p_gather, 0.0)
    y_dense, y_gather = dense.apply(p_dense, x), gather.apply(p_dense, x)
    np.testing.assert_allclose(y_gather, y_dense, rtol=1e-6, atol=1e-6)
    # Not blind to z: another one-hot pattern gives another output.
    other = x.at[:, D : D + S * K].set(jnp.roll(z, 1, -1).reshape(7, -1))
    assert np.abs(np.asarray(gather.apply(p_dense, other) - y_dense)).max() > 1e-2

    def loss(layer):
        return lambda p, x: (layer.apply(p, x) * jnp.arange(U)).sum()

    g_dense = jax.grad(loss(dense), (0, 1))(p_dense, x)
    g_gather = jax.grad(loss(gather), (0, 1))(p_dense, x)
    for a, b in zip(jax.tree.leaves(g_dense), jax.tree.leaves(g_gather), strict=True):
        np.testing.assert_allclose(b, a, rtol=1e-5, atol=1e-6)


def test_onehot_gather_update_matches_the_matmul_update():
    # model.onehot_gather (auto: on for these CPU tests) against the matmul everywhere.
    cfg, agent, update, _ = build("crssm", "continuous")
    off = parse(["model=debug", "mode=crssm", "model.onehot_gather=off"])
    agent_off = make_agent(off.model, off.mode, *SIZES["continuous"], False, False, C)
    batch = random_batch(jax.random.PRNGKey(0), cfg, "continuous")
    state = agent.init(jax.random.PRNGKey(1))
    assert_trees_close(state, agent_off.init(jax.random.PRNGKey(1)), 0.0)
    _, m_on = update(state, batch, jax.random.PRNGKey(2))
    _, m_off = jax.jit(agent_off.update)(state, batch, jax.random.PRNGKey(2))
    assert m_on.keys() == m_off.keys()
    for k in m_on:
        np.testing.assert_allclose(m_on[k], m_off[k], rtol=2e-4, atol=1e-5, err_msg=k)


@pytest.mark.parametrize("gather", ["on", "off"])
def test_observe_taps_give_the_gradient_of_the_plain_scan(gather):
    # model.observe_taps (scan_taps): the observe scan's kernel gradients taken once
    # after the scan equal those autodiff accumulates in the backward loop.
    from mjx_dreamer.agent.world_model import make_world_model

    def grads(taps):
        over = [f"model.onehot_gather={gather}", f"model.observe_taps={taps}"]
        cfg = parse(["model=debug", "mode=crssm", *over])
        wm = make_world_model(cfg.model, cfg.mode, *SIZES["continuous"][:2], False, C)
        params = wm.init(jax.random.PRNGKey(1))
        batch = random_batch(jax.random.PRNGKey(0), cfg, "continuous")
        loss = lambda p: wm.loss(p, batch, jax.random.PRNGKey(2))[0]
        return jax.jit(jax.value_and_grad(loss))(params)

    (l_on, g_on), (l_off, g_off) = grads("on"), grads("off")
    assert l_on == l_off  # the forward pass is the same computation
    rssm = g_off["rssm"]
    for path in (
        ("gru", "kernel"),
        ("img_in", "Dense_0", "kernel"),
        ("obs_out", "Dense_0", "kernel"),
        ("obs_stats", "Dense_0", "kernel"),
    ):
        a, b = rssm, g_on["rssm"]
        for p in path:
            a, b = a[p], b[p]
        assert np.abs(np.asarray(a)).max() > 1e-6, path  # a gradient to compare
        scale = np.abs(np.asarray(a)).max()
        np.testing.assert_allclose(b, a, rtol=0, atol=2e-5 * scale, err_msg=str(path))
    for a, b in zip(jax.tree.leaves(g_off), jax.tree.leaves(g_on), strict=True):
        scale = max(np.abs(np.asarray(a)).max(), 1e-6)
        np.testing.assert_allclose(b, a, rtol=0, atol=2e-5 * scale)
