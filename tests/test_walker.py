"""Contextual MJX Walker: model, contexts, dynamics, observation, reward, parity, batching.

Walker jits cost 5-20 s on the CI CPU, so every test reuses a handful of compiled
functions: one batched reset, one batched and one single 100-step env rollout, and
one single env step for the time_limit_terminal=False wrapper.
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from envs import walker
from envs.episode import make_env

T = 100  # control steps of every rollout (one compiled shape)
C = walker.CONTEXTS
DEFAULT = np.asarray(C.defaults, np.float32)
_M = walker.make_mj_model()
QADR = {_M.joint(j).name: int(_M.jnt_qposadr[j]) for j in range(_M.njnt)}  # by name
LEGS = walker.ids().legs_qpos


@pytest.fixture(scope="module")
def sim():
    """Compiled functions shared by the module."""
    physics = walker.make_physics()
    env = make_env(physics)

    def rollout(state, actions):
        def body(s, a):
            s = env.step(s, a)
            row = dict(
                obs=s.obs,
                reward=s.reward,
                is_first=s.is_first,
                is_last=s.is_last,
                is_terminal=s.is_terminal,
                t=s.t,
                qpos=s.physics.qpos,
                com_vx=s.physics.sensordata[walker.ids().com_vx],
                terms=s.reward_terms,
                ep_terms=s.ep_reward_terms,
            )
            return s, row

        return jax.lax.scan(body, state, actions)

    grid, _ = C.grid()
    keys = jax.random.split(jax.random.key(0), len(grid))
    states = jax.jit(jax.vmap(env.reset))(keys, jnp.asarray(grid)[:, None, :])
    return dict(
        physics=physics,
        env=env,
        grid=grid,
        states=states,
        single=jax.jit(rollout),
        batch=jax.jit(jax.vmap(rollout)),
    )


def _take(states, i):
    return jax.tree.map(lambda x: x[i], states)


def _with_physics(sim, mj_data, context):
    """EnvState of env 0 with its physics replaced by a C MuJoCo state in `context`."""
    m = walker.make_mj_model(context)
    data = mjx.put_data(m, mj_data, impl="jax")
    # put_data commits its arrays to a device; jit keys on that, so round-trip through
    # numpy to match the uncommitted reset states and reuse the compiled rollout.
    data = jax.tree.map(lambda x: jnp.asarray(np.asarray(x)), data)
    ctx = jnp.asarray(context, jnp.float32)
    return _take(sim["states"], 0).replace(
        physics=data, context=ctx, ctx_pool=ctx[None]
    )


def _in_air_state(sim, context, height=20.0):
    m = walker.make_mj_model(context)
    d = mujoco.MjData(m)
    d.qpos[:] = [height, 0.0, 0.2, 0.5, -0.5, 0.1, 0.3, -0.8, -0.1]
    mujoco.mj_forward(m, d)
    return _with_physics(sim, d, context)


# ---------------------------------------------------------------- model & contexts


def test_model_matches_tables():
    m = walker.make_mj_model()
    masses = {b: m.body_mass[m.body(b).id] for b in walker.BODIES}
    table = dict(torso=10.673, right_thigh=4.0579, right_leg=2.7814, right_foot=2.0944)
    for name, mass in table.items():
        assert masses[name] == pytest.approx(mass, abs=1e-3)
        assert masses[name.replace("right", "left")] == pytest.approx(mass, abs=1e-3)
    assert m.body_mass.sum() == pytest.approx(28.540, abs=1e-3)
    np.testing.assert_allclose(
        m.body_inertia[m.body("torso").id], (0.44316, 0.44316, 0.02544), atol=1e-5
    )
    np.testing.assert_allclose(m.body_ipos[m.body("right_thigh").id], (0, 0, -0.225))
    assert (m.nq, m.nv, m.nu, m.ngeom) == (9, 9, 6, 8)
    np.testing.assert_array_equal(m.actuator_gear[:, 0], [100, 50, 20, 100, 50, 20])
    right = [m.joint(j).id for j in ("right_hip", "right_knee", "right_ankle")]
    np.testing.assert_allclose(
        np.degrees(m.jnt_range[right]), [[-20, 100], [-150, 0], [-45, 45]]
    )
    np.testing.assert_array_equal(m.jnt_limited, [0, 0, 0, 1, 1, 1, 1, 1, 1])
    np.testing.assert_allclose(m.dof_damping, [0, 0, 0] + [0.1] * 6)
    np.testing.assert_allclose(m.dof_armature, [0, 0, 0] + [0.01] * 6)
    # Only walker-floor contacts: walker geoms contype 1 / conaffinity 0, floor 1 / 1.
    np.testing.assert_array_equal(m.geom_conaffinity, [1] + [0] * 7)
    np.testing.assert_array_equal(m.geom_contype, [1] * 8)
    assert m.opt.timestep == 0.0025
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_EULERDAMP
    assert m.sensor_type[0] == mujoco.mjtSensor.mjSENS_SUBTREELINVEL
    # Zero pose: torso centre at 1.3, feet resting on the floor.
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    assert d.xpos[m.body("torso").id, 2] == pytest.approx(1.3)
    foot = m.geom("right_foot").id
    assert d.geom_xpos[foot, 2] - m.geom_size[foot, 0] == pytest.approx(0.0, abs=1e-9)


def test_ids_name_the_parts_the_code_reads():
    m = walker.make_mj_model()
    i = walker.ids()
    assert i == walker.model_ids(m)
    span = lambda sl: range(sl.start, sl.stop)
    assert m.body(i.torso).name == "torso" and m.body_parentid[i.torso] == 0
    assert [m.body(k).name for k in span(i.bodies)] == list(walker.BODIES)
    assert [m.geom(k).name for k in span(i.capsules)] == list(walker.BODIES)
    assert [m.joint(k).name for k in span(i.limited)] == list(walker.LEG_JOINTS)
    assert set(np.flatnonzero(m.jnt_limited)) == set(span(i.limited))
    # Actuator k drives leg joint k, whose range the reset draws from.
    np.testing.assert_array_equal(m.actuator_trnid[:, 0], list(span(i.limited)))
    assert [int(m.jnt_qposadr[k]) for k in span(i.limited)] == list(span(i.legs_qpos))
    assert QADR["rooty"] == i.rooty_qpos
    # The sensor address reads the COM x-velocity, the torso z tracks rootz, and the
    # torso's R_zz the pitch rooty.
    d = mujoco.MjData(m)
    d.qpos[QADR["rootz"]], d.qpos[i.rooty_qpos] = 0.2, 0.4
    d.qvel[QADR["rootx"]] = 0.7
    mujoco.mj_forward(m, d)
    assert d.sensordata[i.com_vx] == pytest.approx(0.7)
    assert d.xpos[i.torso, 2] == pytest.approx(1.5)
    assert d.xmat[i.torso].reshape(3, 3)[2, 2] == pytest.approx(np.cos(0.4))
    for solver, (it, ls, damp) in walker.SOLVERS.items():
        o = walker.make_mj_model(solver=solver).opt
        off = bool(o.disableflags & mujoco.mjtDisableBit.mjDSBL_EULERDAMP)
        assert (o.iterations, o.ls_iterations, off) == (it, ls, not damp), solver


def test_context_space():
    grid, changed = C.grid()
    assert grid.shape == (84, 2) and len(changed) == 84
    assert len(C.experts) == 21 and len(set(C.experts)) == 20
    assert C.experts[0] == (0.98, 1.0) and C.experts[-1] == (2.45, 1.8)
    counts = {
        s: {r: C.regions(s).count(r) for r in ("I", "E", "I+E")}
        for s in ("single_0", "single_1", "dual")
    }
    assert counts["single_0"] == {"I": 5, "E": 10, "I+E": 0}
    assert counts["single_1"] == {"I": 5, "E": 9, "I+E": 0}
    assert counts["dual"] == {"I": 13, "E": 30, "I+E": 41}
    for bad in ([0.0, 1.0], [9.81, -0.1], [np.nan, 1.0], [9.81, np.inf]):
        with pytest.raises(ValueError):
            C.validate(bad)
        with pytest.raises(ValueError):
            walker.make_mj_model(bad)
    C.validate([9.81, 0.0])  # zero strength is a valid (powerless) context


def test_apply_context_patches_only_gravity_and_gear():
    model = walker.make_mjx_model()
    patched = walker.apply_context(model, jnp.array([3.5, 1.5]))
    np.testing.assert_array_equal(patched.opt.gravity, [0.0, 0.0, -3.5])
    np.testing.assert_allclose(patched.actuator_gear[:, 0], [150, 75, 30, 150, 75, 30])
    np.testing.assert_array_equal(
        patched.actuator_gear[:, 1:], model.actuator_gear[:, 1:]
    )
    changed = [
        a is not b
        for a, b in zip(jax.tree.leaves(model), jax.tree.leaves(patched), strict=True)
    ]
    assert sum(changed) == 2
    m = walker.make_mj_model([3.5, 1.5])
    np.testing.assert_array_equal(m.opt.gravity, [0.0, 0.0, -3.5])
    np.testing.assert_allclose(m.actuator_gear[:, 0], [150, 75, 30, 150, 75, 30])


def test_reward_against_hand_values():
    r = lambda h, zz, vx: float(walker.walk_reward(h, zz, vx))
    assert r(1.3, 1.0, 0.0) == pytest.approx(1 / 6)
    assert r(1.3, 1.0, 0.5) == pytest.approx(3.5 / 6)
    assert r(1.2, 1.0, 1.0) == pytest.approx(1.0)
    assert r(1.3, 1.0, 3.0) == pytest.approx(1.0)
    assert r(1.3, 1.0, -1.0) == pytest.approx(1 / 6)
    # Torso at 0.6 = one margin below 1.2 -> standing 0.1; lying flat -> upright 0.5.
    assert r(0.6, 0.0, 2.0) == pytest.approx((3 * 0.1 + 0.5) / 4)
    # Half a margin below: gaussian exp(-0.5 (0.5 k)^2) with k^2 = -2 ln 0.1.
    standing = np.exp(-0.5 * 0.25 * (-2 * np.log(0.1)))
    assert r(0.9, -1.0, 0.25) == pytest.approx(3 * standing / 4 * (5 * 0.25 + 1) / 6)
    t = walker.walk_terms(0.9, -0.5, 0.25)
    assert {k: float(v) for k, v in t.items()} == pytest.approx(
        dict(
            standing=standing, upright=0.25, stand=(3 * standing + 0.25) / 4, move=0.25
        )
    )
    assert float(walker.tolerance(0.0, 1.0, np.inf, 0.5, 0.5, "linear")) == 0.0
    assert float(walker.tolerance(0.75, 1.0, np.inf, 0.5, 0.5, "linear")) == 0.75


# ---------------------------------------------------------------- dynamics


@pytest.mark.parametrize("g", [4.9, 14.7])
def test_free_fall_follows_gravity(sim, g):
    state = _in_air_state(sim, [g, 1.0])
    _, rows = sim["single"](state, jnp.zeros((T, 6)))
    z = np.asarray(rows["obs"][:10, 14], np.float64)
    n = np.arange(1, 11) * walker.N_SUBSTEPS
    dt = 0.0025
    # Semi-implicit Euler drops exactly g dt^2 n (n + 1) / 2 after n physics steps.
    np.testing.assert_allclose(21.3 - z, g * dt**2 * n * (n + 1) / 2, atol=1e-3)
    t = n * dt
    np.testing.assert_allclose(21.3 - z, 0.5 * g * t**2, atol=g * dt * t[-1] / 2 + 1e-3)
    # No contact and no torque: the legs keep their pose.
    np.testing.assert_allclose(
        rows["qpos"][9, LEGS], [0.5, -0.5, 0.1, 0.3, -0.8, -0.1], atol=1e-4
    )


def test_strength_scales_joint_acceleration(sim):
    action = jnp.zeros((T, 6)).at[:, 0].set(1.0)  # right hip only
    dq = []
    for s in (0.5, 1.0, 1.5):
        _, rows = sim["single"](_in_air_state(sim, [9.81, s]), action)
        dq.append(float(rows["qpos"][0, QADR["right_hip"]]) - 0.5)
    assert 0 < dq[0] < dq[1] < dq[2]
    # In the air the first control step is nearly torque-proportional.
    np.testing.assert_allclose(np.array(dq) / dq[1], [0.5, 1.0, 1.5], rtol=0.1)


def test_observation_and_reward_terms(sim):
    state, rows = sim["single"](
        _take(sim["states"], 3), jnp.full((T, 6), 0.3, jnp.float32)
    )
    data, obs = state.physics, np.asarray(state.obs)
    np.testing.assert_array_equal(obs, walker.observe(data))
    m, torso = walker.make_mj_model(), walker.ids().torso
    xmat = np.asarray(data.xmat)[[m.body(b).id for b in walker.BODIES]]
    np.testing.assert_allclose(obs[0:14:2], xmat[:, 0, 0])
    np.testing.assert_allclose(obs[1:14:2], xmat[:, 0, 2])
    np.testing.assert_allclose(obs[14], data.xpos[torso, 2])
    np.testing.assert_allclose(obs[15:], data.qvel)
    # Synced after the substeps (dm_control's mj_step1): kinematics match qpos.
    q = np.asarray(data.qpos)
    assert obs[14] == pytest.approx(1.3 + q[QADR["rootz"]], abs=1e-5)
    assert float(data.xmat[torso, 2, 2]) == pytest.approx(
        np.cos(q[QADR["rooty"]]), abs=1e-5
    )
    # The reward terms: in [0, 1], the reward made of them exactly, summed per episode.
    terms = {k: np.asarray(v) for k, v in rows["terms"].items()}
    assert set(terms) == {"standing", "upright", "stand", "move"}
    assert all(np.all((0 <= v) & (v <= 1)) for v in terms.values())
    assert np.ptp(terms["upright"]) > 0.01 and np.ptp(terms["standing"]) > 0.01
    # XLA computes x / 6 as x * (1 / 6) with a fused multiply-add: numpy agrees to
    # rounding, the XLA-compiled composition bit for bit.
    np.testing.assert_array_equal(jax.jit(walker.compose_reward)(terms), rows["reward"])
    recomposed = terms["stand"] * (5 * terms["move"] + 1) / 6
    np.testing.assert_allclose(recomposed, rows["reward"], rtol=1e-6)
    stand = (3 * terms["standing"] + terms["upright"]) / 4
    np.testing.assert_allclose(stand, terms["stand"], rtol=1e-6)
    np.testing.assert_array_equal(
        terms["upright"][-1], walker.reward_terms(data)["upright"]
    )
    for k, v in rows["ep_terms"].items():
        np.testing.assert_allclose(v, np.cumsum(terms[k]), rtol=1e-5)


def test_reset_follows_dm_control(sim):
    q = np.asarray(sim["states"].physics.qpos)
    np.testing.assert_array_equal(q[:, [QADR["rootz"], QADR["rootx"]]], 0.0)
    rooty = q[:, QADR["rooty"]]
    assert np.all(np.abs(rooty) <= np.pi) and rooty.std() > 1.0
    rng = walker.make_mj_model().jnt_range[walker.ids().limited]
    assert np.all((q[:, LEGS] >= rng[:, 0]) & (q[:, LEGS] <= rng[:, 1]))
    np.testing.assert_array_equal(sim["states"].physics.qvel, 0.0)
    np.testing.assert_allclose(sim["states"].obs[:, 14], 1.3, atol=1e-6)


def test_parity_with_c_mujoco(sim):
    """MJX (float32) vs C MuJoCo (float64) on the same model, 20 control steps."""
    context = [9.81, 1.0]
    m = walker.make_mj_model(context)
    d = mujoco.MjData(m)
    d.qpos[:] = [0.0, 0.0, 0.1, 0.3, -0.4, 0.1, -0.2, -0.3, 0.0]
    mujoco.mj_forward(m, d)
    steps = 20
    acts = 0.8 * np.sin(0.3 * np.arange(T)[:, None] + np.arange(6)[None])
    _, rows = sim["single"](
        _with_physics(sim, d, context), jnp.asarray(acts, jnp.float32)
    )
    qpos, reward, com_vx = [], [], []
    torso, vx = walker.ids().torso, walker.ids().com_vx
    for t in range(steps):
        d.ctrl[:] = acts[t]
        mujoco.mj_step(m, d, nstep=walker.N_SUBSTEPS)
        mujoco.mj_forward(m, d)  # dm_control syncs the state after stepping
        qpos.append(d.qpos.copy())
        com_vx.append(d.sensordata[vx])
        r = walker.walk_reward(d.xpos[torso, 2], d.xmat[torso, 8], d.sensordata[vx])
        reward.append(r)
    dq = np.abs(np.asarray(rows["qpos"][:steps]) - np.array(qpos)).max(axis=1)
    dr = np.abs(np.asarray(rows["reward"][:steps]) - np.array(reward)).max()
    dv = np.abs(np.asarray(rows["com_vx"][:steps]) - np.array(com_vx)).max()
    print(
        f"MJX vs C: max |dqpos| per step {np.round(dq, 5)}, |dr| {dr:.2e}, |dvx| {dv:.2e}"
    )
    # float32 vs float64 and two different 2-iteration Newton solvers: identical until
    # contacts become active, then small differences grow chaotically (about 1e-5
    # for the first 18 steps and 1e-3 at step 20 from this state).
    assert dq[:10].max() < 1e-4
    assert dq.max() < 1e-2 and dr < 1e-2 and dv < 5e-2


# ---------------------------------------------------------------- batching & episodes


@pytest.mark.slow  # an end-to-end check: pytest -m slow (CI runs it)
def test_batch_over_eval_contexts_matches_single_envs(sim):
    actions = jax.random.uniform(jax.random.key(1), (84, T, 6), minval=-1, maxval=1)
    _, rows = sim["batch"](sim["states"], actions)
    obs = np.asarray(rows["obs"])
    assert obs.shape == (84, T, 24) and np.isfinite(obs).all()
    np.testing.assert_allclose(sim["states"].context, sim["grid"])
    # Envs in a batch are independent: the same program on a permuted batch gives
    # bit-identical rows.
    perm = np.roll(np.arange(84), 17)
    _, rows_p = sim["batch"](
        jax.tree.map(lambda x: x[perm], sim["states"]), actions[perm]
    )
    np.testing.assert_array_equal(np.asarray(rows_p["obs"]), obs[perm])
    # Unbatched and vmapped XLA programs round differently in float32 (about 1e-6
    # after one control step); contacts and the 2-iteration solver amplify that
    # chaotically (about 1e-4 after 10 steps), so only early steps are compared.
    for i in (0, 40, 83):
        _, single = sim["single"](_take(sim["states"], i), actions[i])
        one = np.asarray(single["obs"])
        np.testing.assert_allclose(one[0], obs[i, 0], rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(one[:10], obs[i, :10], atol=1e-2)
        assert np.isfinite(one).all()


def test_same_key_same_trajectory_contexts_diverge(sim):
    actions = jax.random.uniform(jax.random.key(2), (T, 6), minval=-1, maxval=1)
    base = _take(sim["states"], 0)
    _, a = sim["single"](base, actions)
    _, b = sim["single"](base, actions)
    np.testing.assert_array_equal(a["obs"], b["obs"])
    ctx = jnp.array([14.7, 1.5])
    _, c = sim["single"](base.replace(context=ctx, ctx_pool=ctx[None]), actions)
    assert np.abs(np.asarray(a["obs"]) - np.asarray(c["obs"])).max() > 0.1


@pytest.mark.slow  # an end-to-end check: pytest -m slow (CI runs it)
def test_time_limit_marks_terminal_then_resets(sim):
    state = _take(sim["states"], 5).replace(t=jnp.int32(999))
    _, rows = sim["single"](state, jnp.zeros((T, 6)))
    assert bool(rows["is_last"][0]) and bool(rows["is_terminal"][0])
    assert int(rows["t"][0]) == 1000
    assert bool(rows["is_first"][1]) and float(rows["reward"][1]) == 0.0
    assert int(rows["t"][1]) == 0 and not bool(rows["is_last"][1:].any())
    assert all(float(v[1]) == 0.0 for v in rows["terms"].values())  # as the reward
    assert all(float(v[1]) == 0.0 for v in rows["ep_terms"].values())
    # time_limit_terminal=False: truncation is last but not terminal.
    env = make_env(sim["physics"], time_limit_terminal=False)
    s = jax.jit(env.step)(state, jnp.zeros(6))
    assert bool(s.is_last) and not bool(s.is_terminal)


# ---------------------------------------------------------------- rendering


def test_capsule_segments_zero_pose():
    m = walker.make_mj_model()
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    data = mjx.put_data(m, d, impl="jax")
    half = [m.geom_size[m.geom(b).id, 1] for b in walker.BODIES]
    a, b = walker.capsule_segments(data, jnp.asarray(half))
    torso, foot = walker.BODIES.index("torso"), walker.BODIES.index("right_foot")
    np.testing.assert_allclose(a[torso], [0.0, 1.0], atol=1e-6)  # z 1.0 .. 1.6
    np.testing.assert_allclose(b[torso], [0.0, 1.6], atol=1e-6)
    np.testing.assert_allclose(a[foot], [-0.04, 0.05], atol=1e-6)  # along x
    np.testing.assert_allclose(b[foot], [0.16, 0.05], atol=1e-6)


def test_render(sim):
    render = pytest.importorskip("envs.render")
    if not hasattr(render, "walker_frame"):
        pytest.skip("envs.render.walker_frame not written yet")
    state = _take(sim["states"], 0)
    image = jax.jit(sim["physics"].render)(state.physics, state.context)
    assert image.shape == (64, 64, 3) and image.dtype == jnp.uint8
    assert int(image.max()) > int(image.min())


def test_dm_control_solver_matches_dm_control_stepping():
    """env.solver=dm_control steps like dm_control's Newton 100 / 50; fast does not."""
    ref = walker.make_mj_model(solver="dm_control")
    ref.opt.iterations, ref.opt.ls_iterations, ref.opt.tolerance = 100, 50, 1e-8
    models = {s: walker.make_mj_model(solver=s) for s in walker.SOLVERS}
    d = mujoco.MjData(ref)
    d.qpos[:] = [0.0, 0.0, 0.1, 0.3, -0.4, 0.1, -0.2, -0.3, 0.0]
    mujoco.mj_forward(ref, d)
    rng = np.random.default_rng(0)
    err = {s: [] for s in models}
    for _ in range(60):  # the walker falls and lands: contacts are active
        ctrl = rng.uniform(-1.0, 1.0, 6)
        for s, m in models.items():  # one control step from the reference state
            d2 = mujoco.MjData(m)
            d2.qpos[:], d2.qvel[:], d2.ctrl[:] = d.qpos, d.qvel, ctrl
            mujoco.mj_step(m, d2, nstep=walker.N_SUBSTEPS)
            err[s].append(d2.qvel.copy())
        d.ctrl[:] = ctrl
        mujoco.mj_step(ref, d, nstep=walker.N_SUBSTEPS)
        for s in models:
            err[s][-1] = np.abs(err[s][-1] - d.qvel).max()
    assert np.median(err["dm_control"]) < 1e-6
    assert np.median(err["fast"]) > 1e-2  # 2 / 5 iterations without eulerdamp
    with pytest.raises(ValueError, match="env.solver"):
        walker.make_mj_model(solver="exact")
