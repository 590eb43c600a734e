"""Dreams (mjx_dreamer/dreams.py, dream.py) and model.counterfactual_fraction (CPU, debug).

One tiny pixel CartPole crssm run is trained per module for the end-to-end CLI test;
the other checks use untrained debug agents built directly, one jit per program.
"""

import functools
import json
import os
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import CACHE, run_cli
from PIL import Image

import envs
from envs import render
from mjx_dreamer import config as C
from mjx_dreamer.agent.dreamer import counterfactual_contexts, make_agent
from mjx_dreamer.agent.transition import Transition
from mjx_dreamer.analysis import dreams
from mjx_dreamer.loop import dream, dream_plan
from mjx_dreamer.run import files, rundir, trainer
from mjx_dreamer.run.agents import AgentSpec

# debug preset: prefill 31 iterations x 4 envs = 124 steps, then one chunk of 2 x 4.
RUN = [
    "env=cartpole",
    "obs=pixels",
    "model=debug",
    "mode=crssm",
    "steps=132",
    "train.chunk_iters=2",
    "progress=false",
]


@pytest.fixture(scope="module")
def pixel_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("dreams") / "run"
    return trainer.train(rundir.resolve(RUN + [f"run_dir={run_dir}"]))


def _cli(*args):
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "MJX_DREAMER_CACHE": CACHE}
    return run_cli("dream.py", *args, env=env)


@pytest.mark.slow  # an end-to-end check: pytest -m slow (CI runs it)
def test_cli_end_to_end(pixel_run, tmp_path):
    out = tmp_path / "out"
    r = _cli(
        pixel_run,
        "contexts=0.5,1.0",
        "counterfactual=0.1",
        "episodes=1",
        "steps=12",
        "columns=8",
        f"out={out}",
    )
    assert r.returncode == 0, r.stderr
    assert "counterfactual" in r.stdout and "L imag" in r.stdout  # the table
    s = json.loads((out / "dreams.json").read_text())
    assert s["mode"] == "crssm" and s["post_steps"] == 5 and s["steps"] == 12
    kinds = {
        (p["factual"][1], round(p["conditioning"][1], 2)): p["kind"] for p in s["pairs"]
    }
    assert len(kinds) == 6  # 2 factual x 3 conditioning
    assert kinds[0.5, 0.5] == "factual" and kinds[1.0, 1.0] == "extrapolated"
    assert kinds[0.5, 1.0] == kinds[1.0, 0.1] == "counterfactual"
    for p in s["pairs"]:
        (ep,) = p["episodes"]
        n = ep["length"]
        assert 1 <= n <= 12 and p["length"]["imagined"] == max(0, n - 5)
        png = np.asarray(Image.open(out / ep["files"][0]))
        assert png.shape == (12 + 3 * 68 + 6, 40 + 68 * min(8, n), 3)
        gif = Image.open(out / ep["files"][1])
        assert gif.n_frames == n and gif.size == (2 * 68, 2 * (3 * 68 + 6))
        # The measure on the true frames recovers the factual pole length.
        if p["length"]["true"] is not None:
            assert p["length"]["true"] == pytest.approx(p["factual"][1], abs=0.03)


@pytest.mark.slow  # an end-to-end check: pytest -m slow (CI runs it)
def test_cli_errors_are_one_line(pixel_run, tmp_path):
    r = _cli(pixel_run, "contex=0.1")
    assert r.returncode == 2 and "did you mean 'contexts'" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    r = _cli("--help")
    assert r.returncode == 0 and "counterfactual" in r.stdout
    assert _cli().returncode == 2 and _cli(tmp_path / "nope").returncode == 2
    r = _cli(tmp_path)
    assert r.returncode == 2 and "no config.json" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    for bad, msg in (("contexts=-0.2", "non-physical"), ("agent=3", "out of range")):
        r = _cli(pixel_run, bad)  # refused before jax starts, like the key typo
        assert r.returncode == 2 and msg in r.stderr, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1
    # The same errors in-process (no second jax start-up).
    shutil.copy(os.path.join(pixel_run, "config.json"), tmp_path)
    with pytest.raises(files.CheckpointError, match="no checkpoint"):
        dreams.dream_run(str(tmp_path))
    for bad, msg in (
        ({"contexts": "-0.2"}, "non-physical"),
        ({"agent": 3}, "out of range"),
    ):
        with pytest.raises(ValueError, match=msg):
            dreams.dream_run(pixel_run, **bad)


def test_make_plan_pairs_and_errors():
    space = envs.context_space("cartpole")
    plan = dream_plan.make_plan(space, "0.1,1.0")
    np.testing.assert_allclose(plan.factual, [[9.8, 0.1], [9.8, 1.0]], rtol=1e-6)
    assert plan.pairs == ((0, 0), (0, 1), (1, 0), (1, 1))
    assert dream_plan.make_plan(space, "0.1,1.0", "none").pairs == ((0, 0), (1, 1))
    plan = dream_plan.make_plan(space, "4.9:0.5", "0.2", dim="length")
    np.testing.assert_allclose(plan.conds, [[4.9, 0.5], [9.8, 0.2]], rtol=1e-6)
    for bad in ({"contexts": "x"}, {"contexts": "0"}, {"dim": "mass"}, {"steps": 5}):
        with pytest.raises(ValueError):
            dream_plan.make_plan(space, **bad)


def test_pole_length_exact_on_rendered_frames():
    L = np.asarray([0.1, 0.25, 0.5, 0.75, 1.0])
    grid = np.stack(np.meshgrid(L, [-0.15, 0.0, 0.15], [-1.0, 0.8]), -1).reshape(-1, 3)
    frames = jax.jit(jax.vmap(lambda v: render.cartpole_frame(v[2], v[1], v[0])))(grid)
    got = np.asarray([dreams.pole_length(f) for f in np.asarray(frames)])
    np.testing.assert_allclose(got, grid[:, 0], atol=0.03)
    assert np.isnan(dreams.pole_length(np.full((64, 64, 3), 255, np.uint8)))
    assert np.isnan(dreams.pole_length(np.zeros((64, 64, 3), np.uint8)))


def test_summarize_measures_a_perfect_model(tmp_path):
    env = envs.make("cartpole", "pixels")
    plan = dream_plan.make_plan(
        env.contexts, "0.5,1.0", "0.1", episodes=1, post_steps=2, steps=6
    )
    theta = np.linspace(-0.1, 0.1, 6)
    grid = np.stack(
        np.broadcast_arrays(plan.factual[:, 1:], theta[None]), -1
    )  # [2, 6, 2]
    draw = jax.vmap(lambda v: render.cartpole_frame(0.0, v[1], v[0]))
    frames = np.asarray(jax.jit(draw)(grid.reshape(-1, 2))).reshape(2, 6, 64, 64, 3)
    rows = _rows(B=2, T=6)._replace(image=frames)
    valid = np.ones((2, 6), bool)
    src = [f for f, _ in plan.pairs]  # a model that decodes the factual frames exactly
    dec = {"image": frames[src] / 255.0, "cont": np.ones((len(src), 6))}
    spec = AgentSpec("dual", 0, None)
    res = dreams.summarize(env, spec, plan, rows, valid, dec, 4, str(tmp_path))
    assert [r["kind"] for r in res][:3] == [
        "factual",
        "counterfactual",
        "counterfactual",
    ]
    for r in res:
        assert r["length"]["imag"] == pytest.approx(r["factual"][1], abs=0.03)
        assert r["length"]["detected"] == r["length"]["imagined"] == 4
        assert r["error_imag"] == 0.0 and r["episodes"][0]["pred_termination"] == 0.0
        assert all((tmp_path / f).is_file() for f in r["episodes"][0]["files"])
    fit = dreams._fit(res)  # follows the observation, ignores the conditioning
    assert fit["per_observation"] == pytest.approx(1.0, abs=0.05)
    assert fit["per_conditioning"] == pytest.approx(0.0, abs=0.05)


@functools.cache
def _pixel_agent(mode):
    cfg = C.parse(["model=debug", f"mode={mode}"])
    env = envs.make("cartpole", "pixels")
    agent = make_agent(
        cfg.model, cfg.mode, env.obs_size, env.action_size, True, True, 2
    )
    state = jax.jit(agent.init)(jax.random.PRNGKey(3))
    return env, agent, state, dream.make_dream(agent.wm, 3)


def _rows(B=1, T=8, obs=4, pixels=True):
    """A random [B, T] window (one episode from t = 0, alternating actions)."""
    ks = jax.random.split(jax.random.PRNGKey(0), 2)
    shape = (B, T, 64, 64, 3) if pixels else (B, T, 0)
    is_first = jnp.zeros((B, T), bool).at[:, 0].set(True)
    return Transition(
        obs=jax.random.normal(ks[0], (B, T, obs)),
        image=jax.random.randint(ks[1], shape, 0, 256).astype(jnp.uint8),
        action=jax.nn.one_hot(jnp.arange(T)[None].repeat(B, 0) % 2, 2),
        reward=jnp.zeros((B, T)),
        is_first=is_first,
        is_last=jnp.zeros((B, T), bool),
        is_terminal=jnp.zeros((B, T), bool),
        context=jnp.zeros((B, T, 2)),
    )


@pytest.mark.slow  # an end-to-end check: pytest -m slow (CI runs it)
def test_conditioning_changes_crssm_dreams_not_hidden():
    out = {}
    for mode in ("crssm", "hidden"):
        env, agent, state, dream = _pixel_agent(mode)
        rows = _rows()
        key = jax.random.PRNGKey(1)
        decs = []
        for c in (-2.25, 2.25):  # pole length 0.1 vs 1.0, normalised
            ctx = jnp.full_like(rows.context, 0.0).at[..., 1].set(c)
            decs.append(
                jax.device_get(dream(state.wm, rows._replace(context=ctx), key))
            )
        assert decs[0]["image"].shape == (1, 8, 64, 64, 3) and decs[0][
            "cont"
        ].shape == (1, 8)
        out[mode] = np.abs(decs[0]["image"] - decs[1]["image"]).mean((0, 2, 3, 4))
        assert np.std(decs[0]["image"]) > 1e-3  # a non-degenerate random decoder
    assert np.all(out["crssm"] > 1e-4)  # posterior and imagined steps alike
    assert np.all(out["hidden"] == 0.0)


@functools.cache
def _vector_update(fraction=None):
    extra = [] if fraction is None else [f"model.counterfactual_fraction={fraction}"]
    cfg = C.parse(["model=debug", "mode=crssm", *extra])
    agent = make_agent(cfg.model, cfg.mode, 4, 2, True, False, 2)
    return agent, jax.jit(agent.update)


def _batch(key, B=4, T=16):
    ks = jax.random.split(key, 4)
    is_first = jnp.zeros((B, T), bool).at[:, 0].set(True)
    # Dim 0 fixed (a single-axis setting), dim 1 varies per row.
    ctx = jnp.stack(
        [jnp.full((B,), 0.3), jax.random.uniform(ks[0], (B,), minval=-1)], -1
    )
    return Transition(
        obs=jax.random.normal(ks[1], (B, T, 4)),
        image=jnp.zeros((B, T, 0), jnp.uint8),
        action=jax.nn.one_hot(jax.random.randint(ks[2], (B, T), 0, 2), 2),
        reward=jax.random.normal(ks[3], (B, T)),
        is_first=is_first,
        is_last=jnp.roll(is_first, -1, 1),
        is_terminal=jnp.zeros((B, T), bool),
        context=jnp.broadcast_to(ctx[:, None], (B, T, 2)),
    )


@pytest.mark.slow  # an end-to-end check: pytest -m slow (CI runs it)
def test_counterfactual_fraction_off_is_bit_identical_and_on_changes_actor():
    agent, update = _vector_update()
    state = jax.jit(agent.init)(jax.random.PRNGKey(0))  # eager init is slower
    batch, key = _batch(jax.random.PRNGKey(1)), jax.random.PRNGKey(2)
    ref_state, ref_m = update(state, batch, key)
    _, update0 = _vector_update(0.0)
    s0, m0 = update0(state, batch, key)
    assert set(m0) == set(ref_m) and "imag/counterfactual" not in m0
    for a, b in zip(
        jax.tree.leaves((ref_state, ref_m)), jax.tree.leaves((s0, m0)), strict=True
    ):
        np.testing.assert_array_equal(a, b)
    _, update_cf = _vector_update(0.5)
    s1, m1 = update_cf(state, batch, key)
    assert float(m1["imag/counterfactual"]) == pytest.approx(0.5)
    np.testing.assert_allclose(m1["wm/loss"], ref_m["wm/loss"], rtol=1e-6)  # same WM
    diff = jax.tree.map(lambda a, b: np.abs(a - b).max(), s1.actor, ref_state.actor)
    assert max(jax.tree.leaves(diff)) > 0


def test_counterfactual_contexts_stay_in_the_batch_range():
    ctx = _batch(jax.random.PRNGKey(4)).context.reshape(-1, 2)  # M = 64
    new, mask = counterfactual_contexts(jax.random.PRNGKey(5), ctx, 0.25)
    new, mask, ctx = map(np.asarray, (new, mask, ctx))
    assert mask.sum() == 16
    np.testing.assert_array_equal(new[~mask], ctx[~mask])
    np.testing.assert_array_equal(new[:, 0], ctx[:, 0])  # the fixed dim stays fixed
    assert np.all(new[:, 1] >= ctx[:, 1].min()) and np.all(new[:, 1] <= ctx[:, 1].max())
    assert np.abs(new[mask, 1] - ctx[mask, 1]).max() > 0


def test_counterfactual_fraction_config_errors():
    assert C.parse(["mode=crssm", "model.counterfactual_fraction=1.0"])
    for bad in (
        ["mode=hidden", "model.counterfactual_fraction=0.5"],
        ["mode=concat", "model.counterfactual_fraction=0.1"],
        ["mode=crssm", "model.counterfactual_fraction=1.5"],
        ["mode=crssm", "model.counterfactual_fraction=-0.1"],
    ):
        with pytest.raises(C.ConfigError, match="counterfactual_fraction"):
            C.parse(bad)
    assert C.parse(["mode=hidden"]).model.counterfactual_fraction == 0.0
