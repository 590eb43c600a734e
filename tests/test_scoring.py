"""Scoring protocol (docs/method.md 10) on hand-worked examples; numpy + rliable only."""

import collections

import numpy as np
import pytest
import scipy.stats
from rliable import library as rly
from rliable import metrics

from envs.base import ContextSpace
from mjx_dreamer.analysis import bootstrap as bs
from mjx_dreamer.analysis import intervals as iv
from mjx_dreamer.analysis import scoring as sc

# Direct rliable calls below: arch's "random_state is deprecated" is not ours.
pytestmark = pytest.mark.filterwarnings("ignore:random_state:FutureWarning")

G_SI = (0.98, 1.715, 2.45, 3.185, 3.92, 15.68, 16.66, 17.64, 18.62, 19.6)
G_DE = (0.98, 2.45, 3.92, 15.68, 17.64, 19.6)
# Spaces rebuilt from docs/method.md 8.2, 10.2, 10.5 (independent of envs/*.py).
SPACES = {
    "cartpole": ContextSpace(
        names=("gravity", "length"),
        defaults=(9.8, 0.5),
        lower=(0.0, 0.0),
        strict=(True, True),
        train_lo=(4.9, 0.35),
        train_hi=(14.7, 0.75),
        interp_single=((4.9, 7.35, 9.8, 12.25, 14.7), (0.4, 0.5, 0.6, 0.7)),
        extrap_single=(G_SI, (0.1, 0.15, 0.2, 0.25, 0.3, 0.8, 0.85, 0.9, 0.95, 1.0)),
        interp_double=((4.9, 9.8, 14.7), (0.5, 0.7)),
        extrap_double=(G_DE, (0.1, 0.2, 0.3, 0.8, 0.9, 1.0)),
        experts=(
            *((g, 0.5) for g in (0.98, 2.45, 3.92, 4.9, 9.8, 14.7, 15.68, 17.64, 19.6)),
            *((9.8, v) for v in (0.1, 0.2, 0.3, 0.5, 0.7, 0.8, 0.9, 1.0)),
            (2.45, 0.2),
            (17.64, 0.2),
            (17.64, 0.9),
            (2.45, 0.9),
        ),
    ),
    "walker": ContextSpace(
        names=("gravity", "actuator_strength"),
        defaults=(9.81, 1.0),
        lower=(0.0, 0.0),
        strict=(True, False),
        train_lo=(4.9, 0.5),
        train_hi=(14.7, 1.5),
        interp_single=((4.9, 7.35, 9.81, 12.25, 14.7), (0.5, 0.75, 1.0, 1.25, 1.5)),
        extrap_single=(G_SI, (0.1, 0.2, 0.3, 0.4, 1.6, 1.7, 1.8, 1.9, 2.0)),
        interp_double=((4.9, 9.81, 14.7), (0.5, 1.0, 1.5)),
        extrap_double=(G_DE, (0.1, 0.3, 1.6, 1.8, 2.0)),
        experts=(
            *(
                (g, 1.0)
                for g in (0.98, 2.45, 3.92, 4.9, 9.81, 14.7, 15.68, 17.64, 19.6)
            ),
            *((9.81, s) for s in (0.1, 0.3, 0.5, 1.0, 1.5, 1.6, 1.8, 2.0)),
            (2.45, 0.3),
            (17.64, 0.3),
            (17.64, 1.8),
            (2.45, 1.8),
        ),
    ),
}
COUNTS = {  # docs/method.md 10.3: (I, E, I+E) per setting
    "cartpole": {"single_0": (5, 10, 0), "single_1": (4, 10, 0), "dual": (10, 36, 38)},
    "walker": {"single_0": (5, 10, 0), "single_1": (5, 9, 0), "dual": (13, 30, 41)},
}


@pytest.mark.parametrize("env", ["cartpole", "walker"])
def test_grid_and_region_counts(env):
    space = SPACES[env]
    contexts, changed = space.grid()
    assert contexts.shape == (84, 2) and len(changed) == 84
    assert len(space.experts) == 21 and len({tuple(e) for e in space.experts}) == 20
    for setting, (n_i, n_e, n_ie) in COUNTS[env].items():
        reg = space.regions(setting)
        assert (reg.count("I"), reg.count("E"), reg.count("I+E")) == (n_i, n_e, n_ie)
        assert sum(r is not None for r in reg) == n_i + n_e + n_ie


@pytest.mark.parametrize("env", ["cartpole", "walker"])
def test_env_context_spaces_match_benchmark(env):
    import envs

    try:
        space = envs.context_space(env)
    except (ImportError, AttributeError) as e:
        pytest.skip(f"envs.{env} not importable yet: {e}")
    ref = SPACES[env]
    assert np.allclose(space.grid()[0], ref.grid()[0])
    assert space.grid()[1] == ref.grid()[1]
    assert np.allclose(space.experts, ref.experts)
    for s in sc.COMPARISONS:
        assert space.regions(s) == ref.regions(s)


def _keys(env):
    keys, er, rr = sc.expert_table(SPACES[env], _expert_rows(env), _random_rows(env))
    return keys, er, rr


def _expert_rows(env, seeds=(0, 42)):
    rows = []
    for i, e in enumerate(SPACES[env].experts):
        for j, s in enumerate(seeds):
            rows.append(
                dict(seed=s, context=list(np.float32(e)), mean=100.0 + i + 10 * j)
            )
    return rows


def _random_rows(env):
    return [
        dict(seed=s, context=list(e), mean=float(s))
        for e in SPACES[env].experts
        for s in (1, 3)
    ]


def test_expert_table_dedup_and_max_over_seeds():
    keys, er, rr = _keys("cartpole")
    exp = [tuple(e) for e in SPACES["cartpole"].experts]
    uniq = list(dict.fromkeys(exp))
    assert len(keys) == 20 and [tuple(k) for k in keys] == uniq
    # (9.8, 0.5) is expert #4 and #12: both its rows count, max over all seeds.
    assert er[4] == 100.0 + 12 + 10 and er[0] == 110.0 and np.all(rr == 3.0)
    # A later checkpoint of the same seed replaces the earlier one.
    rows = [
        dict(seed=0, context=[0.98, 0.5], mean=m, checkpoint_step=t)
        for m, t in ((400, 1), (300, 2))
    ]
    with pytest.warns(UserWarning, match="no random baseline"):
        k, e, r = sc.expert_table(SPACES["cartpole"], rows, [])
    assert k.tolist() == [[0.98, 0.5]] and e.tolist() == [300.0] and r.tolist() == [0.0]


def test_nearest_expert_midpoint_ties_first_in_list():
    keys, _, _ = _keys("cartpole")
    grid = sc.snap(SPACES["cartpole"].grid()[0])
    regions = SPACES["cartpole"].regions("single_0")
    ctx = grid[[r is not None for r in regions]]  # the 15 gravity-sweep contexts
    idx, cand = sc.nearest_expert(ctx, keys)
    last, _ = sc.nearest_expert(ctx, keys, tie="last")
    near = {float(c[0]): tuple(keys[i]) for c, i in zip(ctx, idx, strict=True)}
    near_last = {float(c[0]): tuple(keys[i]) for c, i in zip(ctx, last, strict=True)}
    assert near[7.35] == (4.9, 0.5) and near_last[7.35] == (9.8, 0.5)
    assert near[12.25] == (9.8, 0.5) and near_last[12.25] == (14.7, 0.5)
    assert near[1.715] == (0.98, 0.5) and near_last[1.715] == (2.45, 0.5)
    tied = {float(c[0]) for c, k in zip(ctx, cand, strict=True) if len(k) > 1}
    assert tied == {1.715, 3.185, 7.35, 12.25, 16.66, 18.62}  # docs/method.md 10.5
    # float32 round trip of the contexts must not break the ties.
    idx32, _ = sc.nearest_expert(np.float32(ctx), np.float32(keys))
    assert np.array_equal(idx32, idx)


def test_nearest_expert_walker_ties_and_default_first():
    keys, _, _ = _keys("walker")
    grid = sc.snap(SPACES["walker"].grid()[0])
    for setting, dim, want in (
        ("single_0", 0, {1.715, 3.185, 16.66, 18.62}),
        ("single_1", 1, {0.2, 0.4, 0.75, 1.25, 1.7, 1.9}),
    ):
        ctx = grid[[r is not None for r in SPACES["walker"].regions(setting)]]
        idx, cand = sc.nearest_expert(ctx, keys)
        assert {
            float(c[dim]) for c, k in zip(ctx, cand, strict=True) if len(k) > 1
        } == want
    # strength 0.75 ties 0.5 and 1.0; the default (9.81, 1.0) comes first in list order
    # (it is already expert #4 of the gravity list).
    k = keys[idx[np.flatnonzero(np.isclose(ctx[:, 1], 0.75))[0]]]
    assert tuple(k) == (9.81, 1.0)


def test_single_setting_fixed_dim_is_infinitely_far():
    # Only an off-axis expert (2.45, 0.45) and the default: in single_0 the length dim
    # has max - min = 0, so the 0.05 length offset / 1e-6 dwarfs any gravity distance.
    keys = np.array([[2.45, 0.45], [9.8, 0.5]])
    ctx = np.array([[0.98, 0.5], [2.45, 0.5], [9.8, 0.5], [19.6, 0.5]])
    idx, _ = sc.nearest_expert(ctx, keys)
    assert idx.tolist() == [1, 1, 1, 1]
    # Once length varies too (range 0.1-0.5), the off-axis expert wins near g = 2.45:
    # (2.45, 0.5): 0.05 / 0.4 = 0.125 < 7.35 / 18.62 = 0.395.
    idx, _ = sc.nearest_expert(np.vstack([ctx, [[9.8, 0.1]]]), keys)
    assert idx.tolist() == [0, 0, 1, 1, 0]


def test_normalize_hand_worked():
    keys = np.array([[4.9, 0.5], [9.8, 0.5], [14.7, 0.5]])
    er, rr = np.array([500.0, 400.0, 300.0]), np.array([20.0, 40.0, 60.0])
    ctx = np.array([[4.9, 0.5], [7.35, 0.5], [12.25, 0.5], [14.7, 0.5]])
    ret = np.array([[500.0, 260.0, 220.0, 60.0], [20.0, 740.0, 40.0, 540.0]])
    want = np.array([[1.0, 0.5, 0.5, 0.0], [0.0, 1.5, 0.0, 2.0]])  # not clipped
    assert np.allclose(sc.normalize(ret, ctx, keys, er, rr), want)
    # tie="last": 7.35 -> 9.8 (400/40), 12.25 -> 14.7 (300/60).
    got = sc.normalize(ret, ctx, keys, er, rr, tie="last")
    assert np.allclose(got[:, 1:3], [[220 / 360, 160 / 240], [700 / 360, -20 / 240]])


def _grid_rows(env, setting, mode, seeds, value):
    grid, changed = SPACES[env].grid()
    return [
        dict(
            mode=mode,
            setting=setting,
            seed=s,
            context=list(c),
            mean=value(s, i),
            policy="sampled",
            checkpoint_step=1,
        )
        for s in seeds
        for i, c in enumerate(grid)
    ]


def test_score_matrix_default_agent_filtered_like_setting():
    ex = _keys("cartpole")
    rows = _grid_rows(
        "cartpole", "default", "default", (3, 0, 42), lambda s, i: 100.0 + i
    )
    rows += _grid_rows("cartpole", "dual", "crssm", (0,), lambda s, i: 7.0)
    rows = [
        r for r in rows if not (r["seed"] == 42 and r["context"][1] == np.float32(0.1))
    ]
    # seed 42 lacks length 0.1: dropped where that context is scored (single_1, dual).
    for setting, n in (("single_0", 15), ("single_1", 14), ("dual", 84)):
        c = sc.score_matrix(rows, SPACES["cartpole"], setting, "default", ex)
        seeds, dropped = ([0, 42, 3], []) if setting == "single_0" else ([0, 3], [42])
        assert (c.seeds, c.dropped_seeds) == (seeds, dropped)
        assert c.scores.shape == (len(seeds), n) and not c.raw
        reg = SPACES["cartpole"].regions(setting)
        assert [reg[g] for g in c.grid_index] == c.region.tolist()
        manual = sc.normalize(c.returns, c.contexts, *ex)
        assert np.allclose(c.scores, manual)
    assert sc.score_matrix(rows, SPACES["cartpole"], "single_0", "crssm", ex) is None
    raw = sc.score_matrix(rows, SPACES["cartpole"], "dual", "crssm", None)
    assert (
        raw.raw
        and np.all(raw.scores == 7.0)
        and raw.region_scores("I+E").shape == (1, 38)
    )


def test_iqm_matches_trim_mean_and_rliable():
    x = np.random.default_rng(1).normal(size=(7, 13))
    x[0, 0] = 50.0  # an outlier the IQM ignores
    assert iv.iqm(x) == pytest.approx(scipy.stats.trim_mean(x.ravel(), 0.25))
    assert iv.iqm(x) == pytest.approx(metrics.aggregate_iqm(x))
    assert iv.optimality_gap(x) == pytest.approx(np.mean(np.maximum(0, 1 - x)))


def test_iqm_ci_matches_direct_rliable_call():
    rng = np.random.default_rng(2)
    d = {"a": rng.normal(size=(5, 9)), "b": rng.normal(1, 1, size=(3, 4))}
    got = iv.iqm_ci(d, reps=300, seed=7)
    for k, x in d.items():
        np.random.seed(7)  # rliable 1.2.0 resamples with the global np.random
        p, ci = rly.get_interval_estimates(
            {k: x},
            lambda s: np.array([metrics.aggregate_iqm(s)]),
            reps=300,
            random_state=np.random.RandomState(7),
        )
        assert got[k] == pytest.approx((p[k][0], ci[k][0, 0], ci[k][1, 0]))
    both = iv.interval_estimates(d, reps=300, seed=7)
    assert both["a"]["iqm"] == pytest.approx(got["a"])  # joint stats: same draws
    one = iv.iqm_ci({"x": d["a"][:1]}, reps=50)["x"]
    assert one[0] == one[1] == one[2]  # one seed: degenerate but defined


def test_poi_matches_rliable_and_mann_whitney():
    x = np.array([[1.0, 0.0], [2.0, 5.0], [3.0, 5.0]])
    y = np.array([[2.0, 5.0], [0.0, 1.0]])
    # task 0: 1>2 0, 1>0 1, 2=2 .5, 2>0 1, 3>2 1, 3>0 1 -> 4.5/6
    # task 1: 0>5 0, 0>1 0, 5=5 .5, 5>1 1, 5=5 .5, 5>1 1 -> 3/6
    assert iv.mann_whitney(x, y).tolist() == pytest.approx([4.5 / 6, 3 / 6])
    assert iv.probability_of_improvement(x, y) == pytest.approx(7.5 / 12)
    assert iv.probability_of_improvement(x, x) == 0.5
    rng = np.random.default_rng(3)
    a, b = rng.normal(0.3, 1, size=(6, 5)), rng.normal(size=(4, 5))
    got = iv.poi_ci({"ab": (a, b)}, reps=40, seed=5)["ab"]
    np.random.seed(5)
    p, ci = rly.get_interval_estimates(
        {"ab": (a, b)},
        metrics.probability_of_improvement,
        reps=40,
        random_state=np.random.RandomState(5),
    )
    assert got == pytest.approx((p["ab"], *np.ravel(ci["ab"])))
    trunc = iv.poi_ci({"ab": (a, b)}, reps=40, seed=5, truncate=True)["ab"]
    assert trunc[0] == pytest.approx(metrics.probability_of_improvement(a[:4], b))


def test_aggregate_matrix_concat_and_seed_drop():
    ten = np.arange(30.0).reshape(10, 3)
    nine = np.ones((9, 2))
    agg = sc.aggregate_matrix([ten, nine, np.zeros((0, 0))], drop_seed_index=8)
    assert agg.shape == (9, 5) and 24.0 not in agg[:, 0] and np.all(agg[:, 3:] == 1)
    assert sc.aggregate_matrix([ten, nine]).shape == (9, 5)  # cut to fewest runs
    assert sc.seed_sort([3, 2102, 0, 99, 42]) == [0, 42, 2102, 3, 99]


# ------------------------------------------------- seed-level (cluster) bootstrap
def _pct(boot):
    return tuple(np.percentile(boot, [2.5, 97.5]))


def test_seed_bootstrap_resamples_whole_rows_from_its_own_stream():
    rng = np.random.default_rng(4)
    x, y = rng.normal(size=(6, 9)), rng.normal(0.5, 1, size=(4, 9))
    x[2, 3] = y[1, 3]  # a tie counts 1/2
    state = np.random.get_state()
    got = {
        "iqm": bs.seed_iqm_ci(x, 200, 3),
        "diff": bs.seed_iqm_diff_ci(x, y, 200, 3),
        "strat": bs.stratified_iqm_diff_ci(x, y, 200, 3),
        "poi": bs.seed_poi_ci(x, y, 200, 3),
    }
    assert all(
        np.array_equal(a, b) for a, b in zip(state, np.random.get_state(), strict=True)
    )
    # The same draws by hand: default_rng(seed), x's indices first, one loop per rep.
    r = np.random.default_rng(3)
    ix = r.integers(0, 6, (200, 6))
    want = [iv.iqm(x[i]) for i in ix]
    assert got["iqm"] == pytest.approx((iv.iqm(x), *_pct(want)))
    iy = r.integers(0, 4, (200, 4))
    want = [iv.iqm(x[i]) - iv.iqm(y[j]) for i, j in zip(ix, iy, strict=True)]
    assert got["diff"] == pytest.approx((iv.iqm(x) - iv.iqm(y), *_pct(want)))
    want = [iv.mann_whitney(x[i], y[j]).mean() for i, j in zip(ix, iy, strict=True)]
    poi = iv.probability_of_improvement(x, y)
    assert got["poi"] == pytest.approx((poi, *_pct(want)))
    r = np.random.default_rng(3)  # stratified: rows drawn per context
    sx, sy = r.integers(0, 6, (200, 6, 9)), r.integers(0, 4, (200, 4, 9))
    col = lambda m, i: np.take_along_axis(m, i, 0)
    want = [iv.iqm(col(x, i)) - iv.iqm(col(y, j)) for i, j in zip(sx, sy, strict=True)]
    assert got["strat"] == pytest.approx((iv.iqm(x) - iv.iqm(y), *_pct(want)))
    one = bs.seed_iqm_ci(x[:1], 50)
    assert one[0] == one[1] == one[2]  # one seed: no spread


def test_vectorised_stratified_interval_is_rliables():
    x = np.random.default_rng(5).normal(size=(6, 15))
    _, lo, hi = iv.iqm_ci({"x": x}, reps=2000, seed=1)["x"]
    p, vlo, vhi = bs.stratified_iqm_ci(x, 2000, 1)  # other draws, same scheme
    assert p == pytest.approx(iv.iqm(x))
    assert abs(vlo - lo) < 0.1 * (hi - lo) and abs(vhi - hi) < 0.1 * (hi - lo)


def test_seed_level_interval_covers_the_truth_when_seeds_differ():
    # score[s, k] = mu + seed effect [s] + context noise [s, k], both normal: each
    # matrix is symmetric about mu, so the IQM estimates mu exactly (and a difference
    # of two IQMs mu_x - mu_y); P(X > Y) = Phi(d / sd(x - y)) for independent agents.
    # The seed effect (sd 0.1) dwarfs the noise mean's (0.1 / sqrt(20)), which the
    # stratified scheme mistakes for independent runs. Measured (numpy 2.4): seed-level
    # 0.905 / 0.95 / 0.93, stratified 0.445 / 0.51; resampling cells (not rows): 0.475.
    rng, n, reps = np.random.default_rng(2024), 200, 300
    mu_x, mu_y, sd = 0.7, 0.6, 0.1
    poi = scipy.stats.norm.cdf((mu_x - mu_y) / np.sqrt(4 * sd**2))
    hits = collections.Counter()
    for i in range(n):
        x, y = (
            m + rng.normal(0, sd, (10, 1)) + rng.normal(0, sd, (10, 20))
            for m in (mu_x, mu_y)
        )
        cis = {
            "seed": (bs.seed_iqm_ci(x, reps, i), mu_x),
            "stratified": (bs.stratified_iqm_ci(x, reps, i), mu_x),
            "seed diff": (bs.seed_iqm_diff_ci(x, y, reps, i), mu_x - mu_y),
            "stratified diff": (bs.stratified_iqm_diff_ci(x, y, reps, i), mu_x - mu_y),
            "seed poi": (bs.seed_poi_ci(x, y, reps, i), poi),
        }
        hits.update(k for k, ((_, lo, hi), t) in cis.items() if lo <= t <= hi)
    cover = {k: hits[k] / n for k in cis}
    for k in ("seed", "seed diff", "seed poi"):
        assert 0.85 <= cover[k] <= 0.99, cover
    assert cover["stratified"] < 0.75 and cover["stratified diff"] < 0.75, cover
