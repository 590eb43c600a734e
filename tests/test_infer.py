"""Context inference (mjx_dreamer/infer.py): the estimate recovers trained contexts, the
given-context evaluation is untouched, bad options are one-line errors."""

import json
import os
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import run_cli

import envs
from mjx_dreamer.loop import infer
from mjx_dreamer.loop.evaluate import make_evaluate
from mjx_dreamer.run import agents, evaluation, files, inference, rundir, trainer

SPACE = envs.context_space("cartpole")


@pytest.fixture(scope="module")
def trained_dir(tmp_path_factory):
    """A debug-size cRSSM trained on sampled pole lengths (single_1), 1000 steps."""
    d = tmp_path_factory.mktemp("infer") / "run"
    cfg = rundir.resolve(
        [
            "env=cartpole",
            "model=debug",
            "mode=crssm",
            "setting=single_1",
            "seeds=0",
            "train.chunk_iters=250",
            "steps=1000",
            "progress=false",
            f"run_dir={d}",
        ]
    )
    return trainer.train(cfg)


@pytest.fixture(scope="module")
def trained(trained_dir):
    return agents.load_run(trained_dir)


@pytest.fixture
def run_dir(debug_run):
    return debug_run  # conftest: a 2-agent debug cRSSM run (setting=dual)


@pytest.fixture(scope="module")
def loaded(debug_run):
    """The shared run's first agent (parameters with a leading agent axis of 1)."""
    run = agents.load_run(debug_run)
    return run._replace(params=jax.tree.map(lambda x: x[:1], run.params))


def test_scores_accumulate_reset_and_estimate():
    score = jnp.array([[1.0, 2.0], [3.0, -1.0]])
    steps = jnp.array([4, 7])
    ev = jnp.array([[0.5, 0.0], [1.0, 1.0]])
    first = jnp.array([False, True])
    s, n = infer.accumulate(score, steps, ev, first, 0.5)
    np.testing.assert_allclose(s, [[1.0, 1.0], [1.0, 1.0]])  # 0.5 * old + new; reset
    np.testing.assert_array_equal(n, [5, 1])
    cands = jnp.array([[0.0, -1.0], [0.0, 1.0]])
    est, w = infer.estimate(jnp.array([[0.0, jnp.log(3.0)]]), cands, "mean")
    np.testing.assert_allclose(w, [[0.25, 0.75]], rtol=1e-6)
    np.testing.assert_allclose(est, [[0.0, 0.5]], rtol=1e-6)
    est, _ = infer.estimate(jnp.array([[2.0, 1.0]]), cands, "argmax")
    np.testing.assert_array_equal(est, [[0.0, -1.0]])


def test_candidates_span_the_eval_grid_and_fix_untrained_dims():
    grid = np.asarray(SPACE.normalize(SPACE.grid()[0]))
    default = np.asarray(SPACE.normalize(np.asarray(SPACE.defaults, np.float32)))
    one = infer.candidate_grid(SPACE, (1,), 5)
    assert one.shape == (5, 2)
    np.testing.assert_allclose(one[:, 0], default[0])
    np.testing.assert_allclose(one[[0, -1], 1], [grid[:, 1].min(), grid[:, 1].max()])
    assert one[0, 1] < -1.0 and one[-1, 1] > 1.0  # beyond the training range
    both = infer.agent_candidates(SPACE, ["single_1", "dual"], 4)
    assert both.shape == (2, 16, 2)
    # Mixed batch: the single_1 agent's grid repeats its 4 values equally often, so a
    # score that depends only on the candidate gives the same estimate as its own grid.
    f = lambda c: -3.0 * (c[..., 1] - 0.3) ** 2
    for how in infer.ESTIMATES:
        a, _ = infer.estimate(f(both[0])[None], jnp.asarray(both[0]), how)
        own = infer.candidate_grid(SPACE, (1,), 4)
        b, _ = infer.estimate(f(own)[None], jnp.asarray(own), how)
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)
    with pytest.raises(ValueError, match="varied contexts"):
        infer.agent_candidates(SPACE, ["default"], 4)


LENGTHS_IN, LENGTHS_OUT = (0.4, 0.5, 0.7), (0.1, 0.2, 0.9, 1.0)


@pytest.mark.slow  # learns for 1000 steps first: pytest -m slow (CI runs it)
def test_estimate_recovers_trained_context_in_and_out_of_range(trained):
    env, agent, params = trained.env, trained.agent, trained.params
    lengths = LENGTHS_IN + LENGTHS_OUT
    contexts = np.array([[[9.8, v] for v in lengths]], np.float32)
    cands = infer.agent_candidates(SPACE, ["single_1"], 11)
    fallback = SPACE.normalize(np.asarray(SPACE.defaults, np.float32))
    policy = infer.make_inferred_policy(agent, infer.InferSpec(), fallback)
    ev = make_evaluate(env, agent, 8, steps=60, infer=policy)
    out = jax.device_get(ev(params, contexts, jax.random.PRNGKey(3)[None], cands))
    true = np.asarray(SPACE.normalize(contexts[0]))[:, 1]  # [K]
    est = out.estimates.end[0, :, :, 1]  # [K, E] after each episode's last row
    assert np.isfinite(est).all()
    err = np.abs(est - true[:, None]).mean(1)
    lo, hi = cands[0, :, 1].min(), cands[0, :, 1].max()
    chance = ((true - lo) ** 2 + (hi - true) ** 2) / (2 * (hi - lo))  # E|U - c|
    inside = np.arange(len(lengths)) < len(LENGTHS_IN)
    print("error", err.round(2), "chance", chance.round(2))
    assert err[inside].mean() < chance[inside].mean()
    assert err[~inside].mean() < chance[~inside].mean()
    # Not just a pull to the centre: the estimate rises with the true pole length.
    r = np.corrcoef(np.repeat(true, est.shape[1]), est.reshape(-1))[0, 1]
    assert r > 0.5, r


def test_one_true_candidate_reproduces_the_given_evaluation(loaded):
    """With the true context as the only candidate, acting is bit-identical to given."""
    env, agent, params = loaded.env, loaded.agent, loaded.params
    contexts = np.array([[[9.8, 0.75]]], np.float32)  # the top of the training range
    cands = np.asarray(SPACE.normalize(contexts))  # [1, 1, C]
    key = jax.random.PRNGKey(5)[None]
    given = make_evaluate(env, agent, 6, steps=80)(params, contexts, key)
    fallback = SPACE.normalize(np.asarray(SPACE.defaults, np.float32))
    policy = infer.make_inferred_policy(agent, infer.InferSpec(), fallback)
    ev = make_evaluate(env, agent, 6, steps=80, infer=policy)
    inferred = ev(params, contexts, key, cands)
    np.testing.assert_array_equal(given.lengths, inferred.lengths)
    np.testing.assert_array_equal(given.returns, inferred.returns)
    assert given.estimates is None
    np.testing.assert_array_equal(inferred.estimates.end[0, 0], cands[0].repeat(6, 0))


@pytest.mark.slow  # an end-to-end check: pytest -m slow (CI runs it)
def test_grid_rows_in_their_own_file_and_given_rows_unchanged(trained_dir):
    run_dir = trained_dir
    evaluation.evaluate_run(run_dir, episodes=1, random_baseline=False, seed=1)
    path = os.path.join(run_dir, evaluation.EVAL_FILE)
    before = open(path, "rb").read()
    spec = infer.InferSpec(points=5)
    info = inference.evaluate_inferred(run_dir, episodes=2, seed=1, spec=spec)
    assert (info["contexts"], info["candidates"]) == (84, 5)
    assert open(path, "rb").read() == before  # given-context rows untouched
    rows = files.read_jsonl(os.path.join(run_dir, inference.INFER_FILE))
    assert len(rows) == 84 and {r["context_source"] for r in rows} == {"inferred"}
    S = len(infer.RECORD_STEPS)
    for r in rows:
        assert r["mode"] == "crssm" and r["inferred_dims"] == [1]
        assert np.asarray(r["estimate_end_norm"], float).shape == (2, 2)
        assert np.shape(r["estimate_norm"]) == (2, S, 2)
        assert np.shape(r["error_norm"]) == (S, 2)
        # Only the pole length is inferred; gravity stays at its default.
        end = np.asarray(r["estimate_end"], float)
        np.testing.assert_allclose(end[:, 0], 9.8, rtol=1e-5)
        true = np.asarray(r["context_norm"])
        np.testing.assert_allclose(
            r["error_end_norm"][1],
            np.abs(np.asarray(r["estimate_end_norm"])[:, 1] - true[1]).mean(),
            atol=2e-4,
        )
        assert r["estimate_steps"] == list(infer.RECORD_STEPS)
    json.dumps(rows)


def test_cli_bad_options_and_context_free_agents(run_dir, tmp_path):
    hidden = tmp_path / "hidden"
    shutil.copytree(run_dir, hidden)
    cfg = json.load(open(hidden / "config.json"))
    json.dump(cfg | {"mode": "hidden"}, open(hidden / "config.json", "w"))
    one = tmp_path / "one"
    shutil.copytree(run_dir, one)
    json.dump(cfg | {"setting": ["default"]}, open(one / "config.json", "w"))
    for args, msg in [
        ((hidden, "context=inferred"), "read no context"),
        ((one, "context=inferred"), "trained on one context"),
        ((run_dir, "context=guess"), "is not one of ['given', 'inferred']"),
        ((run_dir, "context=inferred", "infer_points=1"), "infer_points must be >= 2"),
        ((run_dir, "context=inferred", "infer_chunk=-1"), "infer_chunk must be >= 0"),
        ((run_dir, "context=inferred", "infer_estimate=median"), "['mean', 'argmax']"),
        ((run_dir, "infer_forget=0.9"), "infer_forget needs context=inferred"),
    ]:
        r = run_cli("eval.py", *args)
        assert r.returncode == 2 and msg in r.stderr, (args, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1, r.stderr


@pytest.mark.parametrize(
    "mode",
    [pytest.param("concat", marks=pytest.mark.slow), "crssm"],  # slow: -m slow
)
def test_every_candidate_is_filtered_and_scored_under_its_own_context(mode):
    """Fresh debug agent, no training: K chains that differ only by their context."""
    from mjx_dreamer import config as C
    from mjx_dreamer.agent.dreamer import make_agent

    cfg = C.parse(["env=cartpole", "model=debug", f"mode={mode}"])
    agent = make_agent(cfg.model, cfg.mode, 4, 2, True, False, 2)
    state = agent.init(jax.random.PRNGKey(0))
    cands = jnp.asarray(infer.candidate_grid(SPACE, (0, 1), 3))  # [9, 2]
    n = 5
    obs = jax.random.normal(jax.random.PRNGKey(1), (2, n, 4))
    first = jnp.array([True, False])

    def filtered(spec):
        inf = infer.make_inference(agent.wm, spec)
        carry, step = inf.init(state.wm, cands, n), jax.jit(inf.step)
        for t in range(2):
            carry, est, w = step(
                state.wm,
                cands,
                carry,
                obs[t],
                jnp.zeros((n, 0), jnp.uint8),
                jnp.ones((n,)),
                jnp.full((n,), first[t]),
                jnp.zeros((n, 2)),
                jax.random.PRNGKey(2 + t),
            )
        return carry, est, w

    carry, est, w = filtered(infer.InferSpec(points=3))
    assert carry.latent.deter.shape == (9, n, cfg.model.deter)
    np.testing.assert_array_equal(carry.steps, [2] * n)
    assert est.shape == (n, 2) and np.allclose(w.sum(-1), 1.0, atol=1e-5)
    # Each candidate's chain is its own: different contexts, different latents and scores.
    assert (
        np.unique(np.asarray(carry.latent.deter[:, 0]).round(6), axis=0).shape[0] == 9
    )
    assert np.unique(np.asarray(carry.score[0]).round(5)).size == 9
    np.testing.assert_allclose(est, w @ cands, rtol=1e-5, atol=1e-6)
    if mode == "crssm":  # chunks of 4, 4 and 1 candidates filter the same chains
        chunked = filtered(infer.InferSpec(points=3, chunk=4))
        for a, b in zip(*map(jax.tree.leaves, (chunked, (carry, est, w))), strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5)


def test_candidate_chunks_fit_the_memory_bound():
    frame = (64, 64, 3)
    per = 64 * 64 * 3 * infer._BYTES_PER_PIXEL
    assert infer.fitting_chunk(10 * 84 * 50, 121, frame) == 1  # 10 pixel agents
    rows = 840
    k = infer.fitting_chunk(rows, 121, frame)
    assert 1 < k < 121 and k * rows * per <= infer.INFER_BYTES
    assert (k + 1) * rows * per > infer.INFER_BYTES
    assert infer.fitting_chunk(4, 121, frame) == 121
    assert infer.fitting_chunk(10 * 84 * 50, 121, ()) == 121  # vector observations


@pytest.mark.slow  # an end-to-end check: pytest -m slow (CI runs it)
def test_sharded_inferred_evaluation_equals_one_device():
    from mjx_dreamer import config as C
    from mjx_dreamer.agent.dreamer import make_agent
    from mjx_dreamer.loop.sharding import agent_mesh

    cfg = C.parse(["env=cartpole", "model=debug", "mode=crssm"])
    env = envs.make("cartpole")
    agent = make_agent(
        cfg.model, cfg.mode, env.obs_size, env.action_size, True, False, 2
    )
    states = jax.vmap(agent.init)(jax.random.split(jax.random.PRNGKey(0), 2))
    contexts = np.broadcast_to(SPACE.grid()[0][:3], (2, 3, 2))
    cands = infer.agent_candidates(SPACE, ["single_1", "dual"], 3)  # [2, 9, 2]
    keys = jax.random.split(jax.random.PRNGKey(1), 2)
    fallback = SPACE.normalize(np.asarray(SPACE.defaults, np.float32))
    policy = infer.make_inferred_policy(agent, infer.InferSpec(points=3), fallback)
    mesh = agent_mesh(2)
    assert mesh is not None  # conftest: 2 host devices
    outs = [
        jax.device_get(
            make_evaluate(env, agent, 2, steps=30, mesh=m, infer=policy)(
                states, contexts, keys, cands
            )
        )
        for m in (mesh, None)
    ]
    np.testing.assert_array_equal(outs[0].lengths, outs[1].lengths)
    # Equal to rounding: the two programs fuse and order their sums differently, and the
    # estimate (a likelihood-weighted mean over candidates) amplifies it (2e-5 measured).
    np.testing.assert_allclose(outs[0].estimates.at, outs[1].estimates.at, atol=1e-4)
    assert outs[0].estimates.at.shape == (2, 3, 2, len(infer.RECORD_STEPS), 2)
