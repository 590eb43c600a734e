"""The paper's headline claims from a report's scores.json, with two intervals each.

Every row of a score matrix is one agent (one seed) that produced all its contexts'
scores, so a seed is a cluster. rliable's stratified bootstrap (the paper's interval,
docs/method.md 10.6) resamples the seeds of each context independently, and one odd
seed can then carry a verdict on its own; the seed-level bootstrap (bootstrap.py)
resamples whole agents. A claim holds only where both intervals say so. Per method the
per-seed mean scores are listed with outlier seeds flagged, and each claim is decided
again without them; several disjoint seed sets each get a verdict beside the pooled one.
claims_md.py writes them as claims.md.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from mjx_dreamer import config as C
from mjx_dreamer.analysis import bootstrap as bs
from mjx_dreamer.analysis import intervals as iv
from mjx_dreamer.analysis import scoring as sc

# The paper's headline claims as (claim, method X, method Y): X beats Y where
# P(X > Y) has its 95% CI above 1/2.
CLAIMS = (
    ("hidden > default: training on many contexts helps", "hidden", "default"),
    ("explicit conditioning helps: concat > hidden", "concat", "hidden"),
    ("explicit conditioning helps: cRSSM > hidden", "crssm", "hidden"),
    ("cRSSM > concat", "crssm", "concat"),
    ("cRSSM > default", "crssm", "default"),
)
MIN_SEEDS = 3  # a bootstrap over fewer seeds has no spread to speak of
OUTLIER_MADS = 3.0
MAD_SCALE = 1.4826  # MAD -> standard deviation of a normal
MEANAD_SCALE = 1.2533  # mean absolute deviation -> standard deviation of a normal
NO_RUNS = "no runs"
HELD = ("holds", "reversed")  # the verdicts a replication can confirm

Key = tuple[str, str, str, str, str]  # env, obs, setting, method, region


def matrices(scores: dict) -> dict[Key, tuple[np.ndarray, list]]:
    """scores.json dict -> {(env, obs, setting, method, region): (scores [S, K], seed labels [S])}.

    Labels are the comparison's ``seeds``; where a file has none, "row i".
    """
    out = {}
    for c in scores["comparisons"]:
        if not len(c["scores"]):
            continue
        x = np.asarray(c["scores"], np.float64).reshape(len(c["scores"]), -1)
        labels = list(c.get("seeds") or [f"row {i}" for i in range(len(x))])
        region = np.asarray(c["region"])
        for r in sc.REGIONS:
            if (region == r).any():
                key = (c["env"], c["obs"], c["setting"], c["method"], r)
                out[key] = (x[:, region == r], labels)
    return out


def pool(sets: Sequence[tuple[str, dict]]) -> dict:
    """[(label, scores.json dict)] of disjoint seed sets -> one scores dict whose
    comparisons concatenate the sets' rows (refused: shared seeds, other contexts)."""
    names = ("env", "obs", "setting", "method")
    merged: dict[tuple, dict] = {}
    for label, scores in sets:
        for c in scores["comparisons"]:
            key = tuple(c[k] for k in names)
            n = len(c["scores"])
            seeds = list(c.get("seeds") or [f"{label} row {i}" for i in range(n)])
            cols = dict(region=list(c["region"]), grid_index=c.get("grid_index"))
            m = merged.setdefault(key, dict(zip(names, key, strict=True)) | cols)
            if (m["region"], m["grid_index"]) != (cols["region"], cols["grid_index"]):
                raise ValueError(f"{label}: {key} is scored on other contexts")
            if shared := set(seeds) & set(m.get("seeds", [])):
                raise ValueError(f"{label}: {key} shares seeds {sorted(shared)}")
            m["scores"] = m.get("scores", []) + [list(row) for row in c["scores"]]
            m["seeds"] = m.get("seeds", []) + seeds
    return {"comparisons": list(merged.values())}


def select(scores: dict, seeds) -> dict:
    """A scores dict with only the rows of the given seed labels (rows keep their order)."""
    keep, out = set(seeds), []
    for c in scores["comparisons"]:
        rows = [i for i, s in enumerate(c.get("seeds") or []) if s in keep]
        if rows:
            cut = dict(c, seeds=[c["seeds"][i] for i in rows])
            out.append(cut | {"scores": [c["scores"][i] for i in rows]})
    return {"comparisons": out}


def split_sets(
    scores: dict, set_of: Callable[[int], int | None] = C.seed_set_of
) -> list[tuple[str, dict]]:
    """A pooled scores dict -> [("set k", its rows)] per seed set (set_of: label -> k)."""
    labels = {s for c in scores["comparisons"] for s in c.get("seeds") or []}
    sets: dict = {}
    for s in labels:
        sets.setdefault(set_of(s), []).append(s)
    order = sorted(sets, key=lambda k: (k is None, k or 0))
    name = lambda k: "no set" if k is None else f"set {k}"
    return [(name(k), select(scores, sets[k])) for k in order]


def side(lo: float, hi: float, tie: float = 0.5) -> int:
    """+1 where the interval [lo, hi] lies above tie, -1 below, 0 where it holds tie."""
    return 1 if lo > tie else -1 if hi < tie else 0


def verdict(
    lo: float, hi: float, seed_lo: float, seed_hi: float, seeds: int, tie: float = 0.5
) -> str:
    """The claim's verdict from the stratified [lo, hi] and seed-level intervals
    (tie: 1/2 for P(X > Y), 0 for IQM(X) - IQM(Y))."""
    if seeds < MIN_SEEDS:
        return "too few seeds"
    strat, by_seed = side(lo, hi, tie), side(seed_lo, seed_hi, tie)
    if strat and strat == by_seed:
        return "holds" if strat > 0 else "reversed"
    if strat:
        return ("holds" if strat > 0 else "reversed") + " (stratified only)"
    return "unresolved"


def outliers(means) -> np.ndarray:
    """Per-seed means [S] -> bool [S]: more than OUTLIER_MADS scaled MADs from their
    median (where the MAD is 0, the scaled mean absolute deviation; none with S < 3)."""
    m = np.asarray(means, np.float64)
    if m.size < MIN_SEEDS:
        return np.zeros(m.shape, bool)
    med = np.median(m)
    dev = np.abs(m - med)
    tiny = 1e-12 * (1 + abs(med))  # float rounding, not spread
    scale = MAD_SCALE * np.median(dev)
    # Saturated scores (most seeds at exactly 1.0) give MAD 0 while one seed may
    # still stand far off; where all seeds are equal neither scale flags any.
    if scale <= tiny:
        scale = MEANAD_SCALE * dev.mean()
    if scale <= tiny:
        return np.zeros(m.shape, bool)
    return dev > OUTLIER_MADS * scale


def seed_summary(x: np.ndarray, labels: list) -> dict:
    """Scores [S, K] and labels [S] -> per-seed means, median, scaled MAD, outliers."""
    means = np.asarray(x, np.float64).mean(1)
    flag = outliers(means)
    med = float(np.median(means))
    mad = MAD_SCALE * float(np.median(np.abs(means - med)))
    return dict(
        seeds=list(labels),
        means=means.tolist(),
        median=med,
        mad=mad,
        outliers=[s for s, f in zip(labels, flag, strict=True) if f],
    )


def compare(x, y, reps: int = 2000, seed: int = 0, truncate: bool = True) -> dict:
    """P(X > Y) of x [N, K] over y [M, K] with both intervals and the verdict; truncate:
    both cut to their first min(N, M) rows, as the report's per-setting POI."""
    x, y = iv.cut(x, y, truncate)
    p, lo, hi = iv.poi_ci({"p": (x, y)}, reps, seed)["p"]
    _, s_lo, s_hi = bs.seed_poi_ci(x, y, reps, seed)
    n = min(len(x), len(y))
    rec = dict(poi=p, lo=lo, hi=hi, seed_lo=s_lo, seed_hi=s_hi, seeds=n)
    rec |= dict(verdict=verdict(lo, hi, s_lo, s_hi, n))
    # The IQMs can order the methods the other way: X may win fewer seed pairs than Y
    # but by larger margins, which the IQM counts and P(X > Y) does not.
    d, d_lo, d_hi = bs.stratified_iqm_diff_ci(x, y, reps, seed)
    _, ds_lo, ds_hi = bs.seed_iqm_diff_ci(x, y, reps, seed)
    diff = dict(diff=d, lo=d_lo, hi=d_hi, seed_lo=ds_lo, seed_hi=ds_hi)
    diff["verdict"] = verdict(d_lo, d_hi, ds_lo, ds_hi, n, tie=0.0)
    return rec | dict(iqm_diff=diff)


def _without(a, b, sa: dict, sb: dict, reps: int, seed: int) -> dict | None:
    """The comparison again without either method's outlier seeds; None: none flagged."""
    if not sa["outliers"] and not sb["outliers"]:
        return None
    ka = [s not in sa["outliers"] for s in sa["seeds"]]
    kb = [s not in sb["outliers"] for s in sb["seeds"]]
    removed = dict(x=sa["outliers"], y=sb["outliers"])
    # Not truncated: cutting to the smaller count would drop an unflagged seed too.
    counts = dict(x_seeds=int(sum(ka)), y_seeds=int(sum(kb)), removed=removed)
    if min(sum(ka), sum(kb)) == 0:
        return counts | dict(seeds=0, verdict="too few seeds")
    return counts | compare(a[ka], b[kb], reps, seed, truncate=False)


def _all_seeds(a, b, reps: int, seed: int) -> dict | None:
    """The comparison over every seed of both methods; None where the counts are equal.

    The claim itself cuts both to their first min(N, M) seeds, as the paper's POI does,
    and which seeds the cut keeps can decide the verdict.
    """
    if len(a) == len(b):
        return None
    counts = dict(x_seeds=len(a), y_seeds=len(b))
    return counts | compare(a, b, reps, seed, truncate=False)


def _in_set(mats: dict, kx: Key, ky: Key, reps: int, seed: int) -> dict:
    """One seed set's comparison of kx over ky; verdict NO_RUNS where it lacks either."""
    if kx not in mats or ky not in mats:
        return dict(verdict=NO_RUNS)
    return compare(mats[kx][0], mats[ky][0], reps, seed)


def _replicated(row: dict) -> bool | None:
    """Every set's verdict is the pooled one, and that is held; None below two sets."""
    if len(row["sets"]) < 2:
        return None
    agree = all(v["verdict"] == row["verdict"] for v in row["sets"])
    return agree and row["verdict"] in HELD


def claims(
    scores: dict | None = None,
    reps: int = 2000,
    *,
    sets: Sequence[tuple[str, dict]] = (),
    seed: int = 0,
) -> list[dict]:
    """Per claim, env, obs, setting and region: P(X > Y) with both 95% CIs, the verdict,
    per-seed means with outliers, the verdict without them, over all seeds where the
    methods' seed counts differ (``all_seeds``; None where equal), and per seed set.

    scores: a report's scores.json dict (the pooled one where sets are given; None:
    pool the sets' rows); sets: [(label, scores.json dict)] of disjoint seed sets.
    ``replicated`` (with two sets or more): every set's verdict is the pooled one, and
    that is *holds* or *reversed*.
    """
    if scores is None:
        if not sets:
            raise ValueError("claims needs scores or sets")
        scores = pool(sets)
    mats = matrices(scores)
    per_set = [(label, matrices(s)) for label, s in sets]
    out = []
    for name, mx, my in CLAIMS:
        for (e, o, s, m, r), (a, la) in mats.items():
            if m != mx or (e, o, s, my, r) not in mats:
                continue
            b, lb = mats[(e, o, s, my, r)]
            row = dict(claim=name, x=mx, y=my, env=e, obs=o, setting=s, region=r)
            row |= compare(a, b, reps, seed)
            row |= dict(x_per_seed=seed_summary(a, la), y_per_seed=seed_summary(b, lb))
            row["without_outliers"] = _without(
                a, b, row["x_per_seed"], row["y_per_seed"], reps, seed
            )
            row["all_seeds"] = _all_seeds(a, b, reps, seed)
            row["sets"] = [
                dict(set=label)
                | _in_set(sm, (e, o, s, mx, r), (e, o, s, my, r), reps, seed)
                for label, sm in per_set
            ]
            row["replicated"] = _replicated(row)
            out.append(row)
    return out
