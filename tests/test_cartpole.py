"""CartPole: MJX vs analytic dynamics, CARL parity, contexts, batching, episodes."""

import collections
import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from envs import cartpole as cp
from envs.episode import make_env

B, T = 6, 20  # one rollout shape for every rollout test: one compile per dynamics
CTX = cp.CONTEXTS
POOL3 = jnp.array([[9.8, 0.5], [4.9, 0.35], [14.7, 0.75]], jnp.float32)


@functools.cache
def _physics(dynamics):
    return cp.make_physics(dynamics)


@functools.cache
def _rollout(dynamics):
    """jit(vmap) (phys0[B], actions[B, T, 2], contexts[B, 2]) -> (obs, reward, term)."""
    physics = _physics(dynamics)

    def one(phys, actions, context):
        def body(p, a):
            p, r, term = physics.step(p, a, context)
            return p, (physics.observe(p), r, term)

        return jax.lax.scan(body, phys, actions)[1]

    return jax.jit(jax.vmap(one))


def _start(dynamics, states):
    """Physics states [B] set by hand from (x, x_dot, theta, theta_dot) rows [B, 4]."""
    s = jnp.asarray(states, jnp.float32)
    if dynamics == "carl":
        return s
    d0 = mjx.make_data(cp.make_mj_model(), impl="jax")
    d = jax.tree.map(lambda x: jnp.broadcast_to(x, (s.shape[0],) + x.shape), d0)
    # mjx.step recomputes forward from qpos/qvel, so nothing else needs setting.
    return d.replace(**_qpos_qvel(d, s))


def _qpos_qvel(d, s):
    """Rows s [..., 4] = (x, x_dot, theta, theta_dot) -> {qpos, qvel} of data d [...]."""
    i = cp.ids()
    x, x_dot, theta, theta_dot = (s[..., k] for k in range(4))
    return dict(
        qpos=d.qpos.at[..., i.slider_qpos].set(x).at[..., i.hinge_qpos].set(theta),
        qvel=d.qvel.at[..., i.slider_dof]
        .set(x_dot)
        .at[..., i.hinge_dof]
        .set(theta_dot),
    )


def _gym_step(state, action, gravity, length):
    """numpy float64 copy of gymnasium 0.29.1 CartPoleEnv.step with CARL's frozen masses."""
    masspole, total_mass, polemass_length, tau = 0.1, 1.1, 0.05, 0.02
    x, x_dot, theta, theta_dot = state
    force = 10.0 if action == 1 else -10.0
    costheta, sintheta = np.cos(theta), np.sin(theta)
    temp = (force + polemass_length * theta_dot**2 * sintheta) / total_mass
    thetaacc = (gravity * sintheta - costheta * temp) / (
        length * (4.0 / 3.0 - masspole * costheta**2 / total_mass)
    )
    xacc = temp - polemass_length * thetaacc * costheta / total_mass
    x = x + tau * x_dot
    x_dot = x_dot + tau * xacc
    theta = theta + tau * theta_dot
    theta_dot = theta_dot + tau * thetaacc
    terminated = bool(
        x < -2.4
        or x > 2.4
        or theta < -12 * 2 * np.pi / 360
        or theta > 12 * 2 * np.pi / 360
    )
    return np.array([x, x_dot, theta, theta_dot]), terminated


def _one_hot(a):
    return jax.nn.one_hot(jnp.asarray(a), 2, dtype=jnp.float32)


# --- contexts -----------------------------------------------------------------


def test_context_space_lists_grid_and_regions():
    assert CTX.names == ("gravity", "length") and CTX.defaults == (9.8, 0.5)
    assert len(CTX.experts) == 21 and len(set(CTX.experts)) == 20
    assert CTX.experts[0] == (0.98, 0.5) and CTX.experts[9] == (9.8, 0.1)
    assert CTX.experts[-4:] == ((2.45, 0.2), (17.64, 0.2), (17.64, 0.9), (2.45, 0.9))
    grid, changed = CTX.grid()
    assert grid.shape == (84, 2) and len(changed) == 84
    assert len({tuple(np.round(g, 4)) for g in grid}) == 84
    expected = {
        "single_0": {"I": 5, "E": 10},
        "single_1": {"I": 4, "E": 10},
        "dual": {"I": 10, "E": 36, "I+E": 38},
    }
    for setting, want in expected.items():
        got = collections.Counter(r for r in CTX.regions(setting) if r is not None)
        assert dict(got) == want, setting


@pytest.mark.parametrize(
    "bad",
    [(0.0, 0.5), (-1.0, 0.5), (9.8, 0.0), (9.8, -0.2), (np.nan, 0.5), (9.8, np.inf)],
)
def test_non_physical_contexts_raise(bad):
    with pytest.raises(ValueError):
        CTX.validate(bad)


def test_valid_contexts_pass():
    np.testing.assert_array_equal(CTX.validate(CTX.grid()[0]), CTX.grid()[0])


def test_apply_context_patches_exactly_the_context_leaves():
    model = mjx.put_model(cp.make_mj_model(), impl="jax")
    pole, pole_geom = cp.ids().pole_body, cp.ids().pole_geom
    g, length = 3.185, 0.85
    patched = cp.apply_context(model, jnp.array([g, length], jnp.float32))
    np.testing.assert_array_equal(patched.opt.gravity, np.float32([0.0, 0.0, -g]))
    np.testing.assert_allclose(patched.body_ipos[pole], [0.0, 0.0, length], rtol=1e-7)
    i = 0.1 * (2 * length) ** 2 / 12
    np.testing.assert_allclose(patched.body_inertia[pole], [i, i, 1e-6], rtol=1e-6)
    np.testing.assert_allclose(
        patched.geom_size[pole_geom, :2], [0.02, length], rtol=1e-7
    )
    np.testing.assert_allclose(
        patched.geom_pos[pole_geom], [0.0, 0.0, length], rtol=1e-7
    )
    # The cart and everything else is untouched; the pole mass stays 0.1.
    others = np.arange(model.nbody) != pole
    np.testing.assert_array_equal(
        patched.body_inertia[others], model.body_inertia[others]
    )
    np.testing.assert_array_equal(patched.body_mass, model.body_mass)
    assert float(model.body_mass[pole]) == pytest.approx(0.1)
    cart_geom = cp.make_mj_model().geom("cart").id
    np.testing.assert_array_equal(
        patched.geom_size[cart_geom], model.geom_size[cart_geom]
    )


def test_ids_name_the_pole_and_the_joints():
    m = cp.make_mj_model()
    ids = cp.ids()
    assert ids == cp.model_ids(m) and all(type(v) is int for v in ids)
    assert m.body(ids.pole_body).name == "pole" and m.geom(ids.pole_geom).name == "pole"
    # The pole's rows are the only ones a pole-length context changes.
    model = mjx.put_model(m, impl="jax")
    a = cp.apply_context(model, jnp.float32([9.8, 0.2]))
    b = cp.apply_context(model, jnp.float32([9.8, 0.9]))
    rows = lambda x, y: set(np.flatnonzero(np.any(np.asarray(x) != np.asarray(y), 1)))
    assert rows(a.body_inertia, b.body_inertia) == {ids.pole_body}
    assert rows(a.body_ipos, b.body_ipos) == {ids.pole_body}
    assert rows(a.geom_size, b.geom_size) == {ids.pole_geom}
    # The qpos / qvel addresses give the observation (x, x_dot, theta, theta_dot).
    d = mjx.make_data(model, impl="jax")
    d = d.replace(
        qpos=d.qpos.at[ids.slider_qpos].set(0.3).at[ids.hinge_qpos].set(-0.05),
        qvel=d.qvel.at[ids.slider_dof].set(1.5).at[ids.hinge_dof].set(0.7),
    )
    np.testing.assert_allclose(_physics("mjx").observe(d), [0.3, 1.5, -0.05, 0.7])
    assert m.joint("slider").type == mujoco.mjtJoint.mjJNT_SLIDE
    assert m.joint("hinge").type == mujoco.mjtJoint.mjJNT_HINGE
    # The MJCF holds the same gym constants as the analytic (carl) step.
    assert m.opt.timestep == cp.TAU and m.actuator_gear[0, 0] == cp.FORCE_MAG
    assert m.body_mass[m.body("cart").id] == cp.MASS_CART
    assert m.body_mass[ids.pole_body] == cp.MASS_POLE
    np.testing.assert_allclose(m.body_inertia[ids.pole_body], cp._rod_inertia(0.5))
    np.testing.assert_array_equal(m.opt.gravity, [0.0, 0.0, -cp.CONTEXTS.defaults[0]])


# --- dynamics -----------------------------------------------------------------


def test_mjx_qacc_equals_consistent_analytic_cartpole():
    rng = np.random.default_rng(0)
    n = 10
    states = rng.uniform(-1.0, 1.0, (n, 4)) * [1.0, 2.0, 0.6, 3.0]
    gravity = rng.uniform(0.5, 20.0, n)
    length = rng.uniform(0.1, 1.0, n)
    ctrl = rng.choice([-1.0, 1.0], n)
    model = mjx.put_model(cp.make_mj_model(), impl="jax")
    d0 = mjx.make_data(model, impl="jax")

    @jax.jit
    @jax.vmap
    def qacc(s, c, u):
        d = d0.replace(ctrl=u[None], **_qpos_qvel(d0, s))
        acc = mjx.forward(cp.apply_context(model, c), d).qacc
        return jnp.stack([acc[cp.ids().slider_dof], acc[cp.ids().hinge_dof]])

    got = np.asarray(
        qacc(
            jnp.float32(states),
            jnp.float32(np.stack([gravity, length], 1)),
            jnp.float32(ctrl),
        )
    )
    # gym's CartPole (docs/method.md 9.1) with a rigid rod: m_p*l = 0.1 * L, M = 1.1.
    th, th_dot = states[:, 2], states[:, 3]
    pml, big_m, force = 0.1 * length, 1.1, 10.0 * ctrl
    temp = (force + pml * th_dot**2 * np.sin(th)) / big_m
    th_acc = (gravity * np.sin(th) - np.cos(th) * temp) / (
        length * (4 / 3 - 0.1 * np.cos(th) ** 2 / big_m)
    )
    x_acc = temp - pml * th_acc * np.cos(th) / big_m
    want = np.stack([x_acc, th_acc], 1)
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-4 * np.abs(want).max())
    # At L = 0.5 the consistent model and CARL's frozen-mass equations coincide.
    half = np.stack([gravity, np.full(n, 0.5)], 1)
    got = qacc(jnp.float32(states), jnp.float32(half), jnp.float32(ctrl))
    carl = jax.vmap(cp.carl_accelerations)(
        jnp.float32(states), jnp.float32(10.0 * ctrl), jnp.float32(half)
    )
    np.testing.assert_allclose(got, np.stack(carl, 1), rtol=1e-4, atol=1e-4)


def test_carl_step_reproduces_gym_with_frozen_masses():
    rng = np.random.default_rng(1)
    contexts = np.array(
        [[9.8, 0.5], [9.8, 0.1], [9.8, 1.0], [2.45, 0.2], [19.6, 0.9], [4.9, 0.35]]
    )
    starts = rng.uniform(-0.1, 0.1, (B, 4))
    actions = rng.integers(0, 2, (B, T))
    obs, reward, term = _rollout("carl")(
        _start("carl", starts), _one_hot(actions), jnp.float32(contexts)
    )
    obs, term = np.asarray(obs, np.float64), np.asarray(term)
    np.testing.assert_array_equal(reward, 1.0)
    for b in range(B):
        prev = np.float32(starts[b]).astype(np.float64)
        for t in range(T):
            want, want_term = _gym_step(prev, actions[b, t], *contexts[b])
            # One step from the same float32 state: equal up to float32 rounding.
            np.testing.assert_allclose(obs[b, t], want, rtol=2e-6, atol=1e-6)
            assert bool(term[b, t]) == want_term
            prev = obs[b, t]


@pytest.mark.parametrize("dynamics", ["mjx", "carl"])
def test_gravity_speeds_and_length_slows_the_fall(dynamics):
    contexts = jnp.float32(
        [[4.9, 0.5], [9.8, 0.5], [19.6, 0.5], [9.8, 0.3], [9.8, 0.6], [9.8, 1.0]]
    )
    starts = np.tile([0.0, 0.0, 0.03, 0.0], (B, 1))
    actions = _one_hot(np.tile(np.arange(T) % 2, (B, 1)))  # alternate -F / +F
    obs, _, _ = _rollout(dynamics)(_start(dynamics, starts), actions, contexts)
    theta = np.asarray(obs[:, 12, 2])  # 0.24 s in: before any |theta| > 12 deg
    assert np.all(theta > 0.03), theta  # a +theta pole falls toward +theta
    assert theta[0] < theta[1] < theta[2], theta
    assert theta[3] > theta[4] > theta[5], theta


# --- batching through make_env ------------------------------------------------


@functools.cache
def _env_run(dynamics, batched):
    env = make_env(_physics(dynamics))

    def run(key, pool, actions):
        def body(s, a):
            s = env.step(s, a)
            return s, (s.obs, s.is_first, s.reward)

        return jax.lax.scan(body, env.reset(key, pool), actions)[1]

    if batched:
        run = jax.vmap(run, in_axes=(None, 0, None))  # same key and actions for all
    return jax.jit(run)


@pytest.mark.slow  # pytest -m slow (CI runs it); contexts change physics: tests above
def test_batch_over_84_grid_contexts_matches_single_envs():
    grid = jnp.asarray(CTX.grid()[0])
    pools = grid[:, None, :]  # [84, 1, 2]: each env fixed to one grid context
    actions = _one_hot(jax.random.randint(jax.random.PRNGKey(3), (200,), 0, 2))
    key = jax.random.PRNGKey(7)
    obs, is_first, reward = _env_run("mjx", True)(key, pools, actions)
    assert obs.shape == (84, 200, 4) and np.all(np.isfinite(obs))
    assert np.any(is_first[:, 1:]) and np.all(reward[is_first] == 0.0)
    single = _env_run("mjx", False)
    rows = {}
    for i in (0, 17, 30, 83):
        rows[i], f, _ = single(key, pools[i], actions)
        np.testing.assert_allclose(rows[i], obs[i], rtol=1e-6, atol=1e-6)
        np.testing.assert_array_equal(f, is_first[i])
    again, _, _ = single(key, pools[17], actions)
    np.testing.assert_array_equal(again, rows[17])  # same key and context: same run
    # Same key and actions everywhere, so rows differ only through their context.
    first_steps = np.asarray(obs[:, :5]).reshape(84, -1)
    dist = np.abs(first_steps[:, None] - first_steps[None]).max(-1)
    assert np.all(dist[~np.eye(84, dtype=bool)] > 1e-6)


# --- episode semantics --------------------------------------------------------


@functools.cache
def _carl_env(time_limit_terminal):
    env = make_env(_physics("carl"), time_limit_terminal=time_limit_terminal)
    return env, jax.jit(env.reset), jax.jit(env.step)


def _set(state, s):
    return state.replace(physics=jnp.float32(s))


def test_termination_row_then_reset_row():
    _, reset, step = _carl_env(True)
    push = _one_hot(1)
    for s in ([2.39, 1.0, 0.0, 0.0], [0.0, 0.0, 0.2, 1.0], [0.0, 0.0, -0.2, -1.0]):
        state = _set(reset(jax.random.PRNGKey(0), POOL3), s)
        state = step(state, push)
        assert bool(state.is_last) and bool(state.is_terminal)
        assert float(state.reward) == 1.0 and int(state.t) == 1
        state = step(state, push)
        assert bool(state.is_first) and not bool(state.is_last)
        assert float(state.reward) == 0.0 and int(state.t) == 0
        assert float(state.ep_return) == 0.0 and np.all(np.abs(state.obs) <= 0.1)
    # A safe state does not end the episode.
    state = step(_set(reset(jax.random.PRNGKey(0), POOL3), [0.0] * 4), push)
    assert not bool(state.is_last) and not bool(state.is_terminal)


@pytest.mark.parametrize("time_limit_terminal", [True, False])
def test_time_limit_at_500(time_limit_terminal):
    _, reset, step = _carl_env(time_limit_terminal)
    state = _set(reset(jax.random.PRNGKey(1), POOL3), [0.0] * 4)
    state = step(state.replace(t=jnp.int32(498)), _one_hot(0))
    assert not bool(state.is_last) and int(state.t) == 499
    state = step(state, _one_hot(1))
    assert int(state.t) == 500 and bool(state.is_last) and float(state.reward) == 1.0
    assert bool(state.is_terminal) == time_limit_terminal
    state = step(state, _one_hot(1))
    assert bool(state.is_first) and int(state.t) == 0 and float(state.reward) == 0.0


def test_episodes_walk_the_context_pool_before_repeating():
    _, reset, step = _carl_env(True)
    for seed in range(3):
        state = reset(jax.random.PRNGKey(seed), POOL3)
        seen = [tuple(np.asarray(state.context))]
        for _ in range(8):  # end each episode at once: terminate, then reset row
            state = step(_set(state, [2.39, 1.0, 0.0, 0.0]), _one_hot(1))
            state = step(state, _one_hot(1))
            assert bool(state.is_first)
            seen.append(tuple(np.asarray(state.context)))
        pool = {tuple(np.asarray(c)) for c in POOL3}
        for start in (0, 3, 6):
            assert set(seen[start : start + 3]) == pool, seen


# --- rendering (envs/render.py is written separately) ------------------------


def test_render_reads_x_theta_and_length():
    render = pytest.importorskip("envs.render")
    if not hasattr(render, "cartpole_frame"):
        pytest.skip("envs.render.cartpole_frame not written yet")
    s = [0.5, 0.0, 0.1, 0.0]
    ctx = jnp.float32([9.8, 0.5])
    carl = _physics("carl").render(jnp.float32(s), ctx)
    mjx_frame = _physics("mjx").render(
        jax.tree.map(lambda x: x[0], _start("mjx", [s])), ctx
    )
    assert carl.shape == (64, 64, 3) and carl.dtype == jnp.uint8
    np.testing.assert_array_equal(mjx_frame, carl)  # same (x, theta, L) -> same frame
    longer = _physics("carl").render(jnp.float32(s), jnp.float32([9.8, 1.0]))
    moved = _physics("carl").render(jnp.float32([-0.5, 0.0, 0.1, 0.0]), ctx)
    assert np.any(longer != carl) and np.any(moved != carl)
    assert np.all(
        _physics("carl").render(jnp.float32(s), jnp.float32([1.0, 0.5])) == carl
    )
