"""claims.py and claims_md.py: verdicts from both intervals, outlier seeds, unequal seed
counts, replication across seed sets."""

import numpy as np
import pytest

from mjx_dreamer import config as C
from mjx_dreamer.analysis import claims as cl
from mjx_dreamer.analysis import claims_md

# Direct rliable calls below: arch's "random_state is deprecated" is not ours.
pytestmark = pytest.mark.filterwarnings("ignore:random_state:FutureWarning")

REGION = ["I"] * 6 + ["E"] * 6


def _comparison(method, scores, seeds=None, region=REGION, setting="dual"):
    c = dict(env="cartpole", obs="features", setting=setting, method=method)
    c |= dict(scores=np.asarray(scores).tolist(), region=list(region))
    return c if seeds is None else c | dict(seeds=list(seeds))


def _rows(scores, reps=200, **kw):
    """claims() keyed by (claim's last words, setting, region)."""
    return {
        (r["claim"].split(":")[-1].strip(), r["setting"], r["region"]): r
        for r in cl.claims(scores, reps, **kw)
    }


@pytest.mark.parametrize(
    "strat, seed, n, want",
    [
        ((0.55, 0.60), (0.52, 0.70), 10, "holds"),
        ((0.55, 0.60), (0.45, 0.70), 10, "holds (stratified only)"),
        ((0.30, 0.45), (0.20, 0.48), 10, "reversed"),
        ((0.30, 0.45), (0.20, 0.55), 10, "reversed (stratified only)"),
        ((0.45, 0.55), (0.52, 0.60), 10, "unresolved"),  # seed-level alone: no
        ((0.50, 0.60), (0.51, 0.60), 10, "unresolved"),  # lo at 1/2 is not above
        ((0.60, 0.70), (0.60, 0.70), 2, "too few seeds"),
    ],
)
def test_verdict_needs_both_intervals(strat, seed, n, want):
    assert cl.verdict(*strat, *seed, n) == want


def test_claims_read_a_reports_scores_as_study_did():
    rng = np.random.default_rng(0)
    good, bad = rng.uniform(0.8, 1.0, (5, 12)), rng.uniform(0.0, 0.2, (5, 12))
    scores = {
        "comparisons": [
            _comparison("hidden", good),  # hidden > default: holds
            _comparison("default", bad),
            _comparison("concat", bad),  # concat > hidden: reversed
            _comparison("crssm", rng.uniform(0.0, 1.0, (5, 12))),
            _comparison("crssm", good[:2], setting="single_0", region=["E"] * 12),
            _comparison("default", bad[:2], setting="single_0", region=["E"] * 12),
        ]
    }
    got = _rows(scores)
    assert got[("training on many contexts helps", "dual", "I")]["verdict"] == "holds"
    assert got[("concat > hidden", "dual", "E")]["verdict"] == "reversed"
    assert got[("cRSSM > default", "single_0", "E")]["verdict"] == "too few seeds"
    r = got[("training on many contexts helps", "dual", "E")]
    assert (r["poi"], r["seed_lo"], r["seed_hi"]) == pytest.approx((1.0, 1.0, 1.0))
    assert r["x_per_seed"]["seeds"] == [f"row {i}" for i in range(5)]  # no labels
    md = claims_md.claims_markdown(cl.claims(scores, 200))
    assert md.count("| cartpole-features | dual |") == len(got) - 1
    assert "## Replication" not in md  # no seed sets given


def _one_bad_seed():
    """cRSSM = nine agents; hidden = a bad agent (seed 0) and the same nine again."""
    rng = np.random.default_rng(1)
    effect = np.array([-0.04, -0.03, -0.02, -0.01, 0.01, 0.02, 0.03, 0.04, 0.0])
    base = 0.9 + effect[:, None] + rng.normal(0, 0.02, (9, 84))
    bad = 0.43 + rng.normal(0, 0.02, (1, 84))
    labels = C.SEED_LABELS
    return {
        "comparisons": [
            _comparison("crssm", base, labels[:9], ["E"] * 84),
            _comparison("hidden", np.vstack([bad, base]), labels, ["E"] * 84),
        ]
    }


def test_one_outlier_seed_carries_only_the_stratified_verdict():
    # Per context every cRSSM agent beats the bad hidden one, so the stratified
    # interval lies above 1/2; a resample without that agent compares the nine with
    # themselves, so the seed-level one reaches 1/2. Without it: exactly 1/2.
    (row,) = cl.claims(_one_bad_seed(), 300)
    assert row["claim"].endswith("cRSSM > hidden") and row["seeds"] == 9
    assert row["lo"] > 0.5 >= row["seed_lo"]
    assert row["verdict"] == "holds (stratified only)"
    assert row["y_per_seed"]["outliers"] == [0] and row["x_per_seed"]["outliers"] == []
    w = row["without_outliers"]
    assert w["removed"] == {"x": [], "y": [0]}
    assert (w["x_seeds"], w["y_seeds"], w["poi"]) == (9, 9, 0.5)
    assert w["verdict"] == "unresolved"
    md = claims_md.claims_markdown([row])
    assert "**0: 0.426**, 42: 0.858" in md  # the outlier seed, named by its label
    without = md.split("## Without outlier seeds", 1)[1]
    assert "| hidden 0 | 9 vs 9 |" in without
    assert "| unresolved | holds (stratified only) |" in without


def test_outlier_rule_uses_scaled_mads_and_a_zero_mad_guard():
    # median 0, MAD 1: the bound is 3 x 1.4826 = 4.45 (3 unscaled MADs would flag 4.4)
    base = [0.0, 1.0, -1.0, 1.0, -1.0, 0.0]
    assert not cl.outliers(base + [4.4]).any()
    assert cl.outliers(base + [4.5]).tolist() == [False] * 6 + [True]
    # Saturated seeds (MAD 0): the mean absolute deviation stands in.
    assert cl.outliers([1.0] * 6 + [0.4]).tolist() == [False] * 6 + [True]
    assert not cl.outliers([1.0] * 5).any() and not cl.outliers([1.0, 0.1]).any()
    summ = cl.seed_summary(np.array([[1.0, 1.0]] * 6 + [[0.4, 0.4]]), list("abcdefg"))
    assert summ["outliers"] == ["g"] and summ["mad"] == 0.0 and summ["median"] == 1.0
    clean = {"comparisons": [dict(c) for c in _one_bad_seed()["comparisons"]]}
    clean["comparisons"][1]["scores"] = clean["comparisons"][1]["scores"][1:]
    clean["comparisons"][1]["seeds"] = C.SEED_LABELS[1:]
    (row,) = cl.claims(clean, 100)
    assert row["without_outliers"] is None
    assert "No seed is flagged." in claims_md.claims_markdown([row])


def _set(labels, good, bad, concat):
    """One seed set's scores: hidden and cRSSM good, default bad, concat as given."""
    return {
        "comparisons": [
            _comparison("hidden", good, labels),
            _comparison("default", bad, labels),
            _comparison("concat", concat, labels),
            _comparison("crssm", good, labels),  # = hidden: P(X > Y) exactly 1/2
        ]
    }


def test_replication_across_two_seed_sets():
    rng = np.random.default_rng(2)
    draw = lambda lo: rng.uniform(lo, lo + 0.2, (5, 12))
    a, b = C.seed_labels(0, 5), C.seed_labels(1, 5)
    sets = [
        ("set 0", _set(a, draw(0.8), draw(0.0), draw(1.2))),  # concat > hidden
        ("set 1", _set(b, draw(0.8), draw(0.0), draw(0.0))),  # concat < hidden
    ]
    pooled = cl.pool(sets)
    assert [c["seeds"] for c in pooled["comparisons"]] == [[*a, *b]] * 4
    # Splitting the pooled report by seed set gives the sets back.
    split = cl.split_sets(pooled)
    assert [label for label, _ in split] == ["set 0", "set 1"]
    assert (
        split[1][1]["comparisons"][0]["scores"]
        == sets[1][1]["comparisons"][0]["scores"]
    )
    got = _rows(pooled, sets=split)
    assert got == _rows(None, sets=sets)  # pooling the sets is the same
    r = got[("training on many contexts helps", "dual", "E")]
    assert [v["verdict"] for v in r["sets"]] == ["holds", "holds"]
    assert r["verdict"] == "holds" and r["seeds"] == 10 and r["replicated"] is True
    r = got[("concat > hidden", "dual", "I")]
    assert [v["verdict"] for v in r["sets"]] == ["holds", "reversed"]
    assert r["replicated"] is False
    r = got[("cRSSM > hidden", "dual", "I")]  # agreeing, but on unresolved
    assert {v["verdict"] for v in r["sets"]} == {r["verdict"]} == {"unresolved"}
    assert r["replicated"] is False
    md = claims_md.claims_markdown(list(got.values()))
    rep = md.split("## Replication across seed sets", 1)[1]
    assert "| claim | where | set 0 | set 1 | pooled | replicated |" in rep
    held = "holds (1.00, 5 seeds)"
    assert f"| {held} | {held} | holds (1.00, 10 seeds) | yes |" in rep
    with pytest.raises(ValueError, match="shares seeds"):
        cl.pool([sets[0], ("again", sets[0][1])])
    # One set alone: nothing to replicate.
    alone = cl.claims(sets[0][1], 100, sets=sets[:1])
    assert {r["replicated"] for r in alone} == {None}


def test_iqm_difference_can_oppose_the_poi_and_is_marked():
    """cRSSM loses 8 of 12 contexts to concat by 0.02 and wins 4 by 0.7: P(cRSSM >
    concat) is about 1/3 (reversed) while IQM(cRSSM) - IQM(concat) is about +0.1 (holds);
    claims.md marks the IQM verdict as opposing the POI's."""
    rng = np.random.default_rng(0)
    noise = lambda: rng.uniform(-0.005, 0.005, (5, 12))
    x = np.where(np.arange(12) < 8, 0.48, 0.9) + noise()
    y = np.where(np.arange(12) < 8, 0.50, 0.2) + noise()
    region = ["E"] * 12
    scores = {
        "comparisons": [
            _comparison("crssm", x, region=region),
            _comparison("concat", y, region=region),
        ]
    }
    row = _rows(scores)[("cRSSM > concat", "dual", "E")]
    assert row["verdict"] == "reversed" and row["poi"] == pytest.approx(1 / 3, abs=0.01)
    assert row["iqm_diff"]["verdict"] == "holds"
    assert row["iqm_diff"]["diff"] == pytest.approx(0.1, abs=0.02)
    assert "holds (**opposes the POI**)" in claims_md.claims_markdown(
        cl.claims(scores, 200)
    )


def test_unequal_seed_counts_get_the_claim_over_all_seeds():
    """cRSSM has 10 seeds, its first five below hidden's five and its last five above:
    the claim cut to the first five is reversed, over all ten it is unresolved (P = 1/2
    per context), and claims.md shows both; equal counts add nothing."""
    rng = np.random.default_rng(3)
    draw = lambda lo: rng.uniform(lo, lo + 0.1, (5, 12))
    x = np.concatenate([draw(0.3), draw(0.7)])
    scores = {
        "comparisons": [_comparison("crssm", x), _comparison("hidden", draw(0.5))]
    }
    row = _rows(scores)[("cRSSM > hidden", "dual", "E")]
    assert row["seeds"] == 5 and row["poi"] == 0.0 and row["verdict"] == "reversed"
    w = row["all_seeds"]
    assert (w["x_seeds"], w["y_seeds"], w["poi"]) == (10, 5, 0.5)
    assert w["verdict"] == "unresolved"
    section = claims_md.claims_markdown([row]).split("## All seeds where", 1)[1]
    assert "| 10 vs 5 | 0.50 [" in section and "| unresolved | reversed |" in section
    scores["comparisons"][0]["scores"] = x[:5].tolist()
    (same,) = [r for r in cl.claims(scores, 100) if r["region"] == "E"]
    assert same["all_seeds"] is None
    assert "## All seeds where" not in claims_md.claims_markdown([same])
