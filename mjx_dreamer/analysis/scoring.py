"""Expert-normalised score matrices and their summaries (docs/method.md 10).

Pure numpy on host; ``summarize`` puts the seed-level (whole-agent) intervals of
mjx_dreamer/analysis/bootstrap.py beside rliable's (mjx_dreamer/analysis/intervals.py). Contexts are
matched by value after rounding to 6 significant digits (``snap``), so float32 round
trips (7.3499999 vs 7.35) neither break grid matching nor turn exact midpoint ties into
near-ties.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections import defaultdict
from typing import Any

import numpy as np

from mjx_dreamer.analysis import bootstrap as bs
from mjx_dreamer.analysis.intervals import cut, interval_estimates, poi_ci
from mjx_dreamer.config import RANDOM_SEEDS, SEED_LABELS

METHODS = ("default", "hidden", "concat", "crssm")
COMPARISONS = ("single_0", "single_1", "dual")
REGIONS = ("I", "E", "I+E")
SEED_ORDER = SEED_LABELS  # docs/method.md 10.7
TIE_TOL = 1e-9  # distances within this of the minimum count as an exact tie


def snap(contexts: Any) -> np.ndarray:
    """Contexts [..., C] -> float64 rounded to 6 significant digits (value-matching key)."""
    c = np.asarray(contexts, np.float64)
    scale = 10.0 ** (5 - np.floor(np.log10(np.abs(np.where(c == 0, 1.0, c)))))
    return np.round(c * scale) / scale


def seed_sort(seeds) -> list[int]:
    """Seed labels in docs/method.md 10.7 order, unknown labels after them (ascending)."""
    rank = {s: i for i, s in enumerate(SEED_ORDER)}
    return sorted(set(seeds), key=lambda s: (rank.get(s, len(rank)), s))


def _step(r: dict) -> int:
    return int(r.get("checkpoint_step", 0))


def latest_rows(rows: list[dict]) -> tuple[list[dict], list[tuple[dict, str]]]:
    """Per agent (env, obs, mode, setting, seed, policy; expert context), keep one file's
    rows of its largest checkpoint_step -> (kept, [(dropped row, why)]).

    Rows tagged with ``_file`` (report.load_rows) that repeat an agent at the same step
    are kept from the first file only; untagged rows are never treated as repeats.
    """
    group = lambda r: (
        *(r.get(k) for k in ("env", "obs", "mode", "setting", "seed")),
        r.get("policy", "sampled"),
        tuple(snap(r["context"])) if r.get("setting") == "specific" else None,
    )
    best: dict[tuple, tuple[int, str | None]] = {}
    for r in rows:
        g, t, f = group(r), _step(r), r.get("_file")
        if g not in best or t > best[g][0]:
            best[g] = (t, f)
    kept, dropped = [], []
    for r in rows:
        t, f = best[group(r)]
        if _step(r) < t:
            dropped.append((r, f"superseded by checkpoint {t} ({f or 'same files'})"))
        elif f is not None and r.get("_file") not in (None, f):
            dropped.append((r, f"same agent and checkpoint as in {f}"))
        else:
            kept.append(r)
    return kept, dropped


def _latest(rows: list[dict]) -> list[dict]:
    """Keep, per seed, only the rows of its largest checkpoint_step."""
    best: dict[int, int] = {}
    for r in rows:
        s, t = r["seed"], _step(r)
        best[s] = max(best.get(s, t), t)
    return [r for r in rows if _step(r) == best[r["seed"]]]


def _best_mean(rows: list[dict]) -> float:
    """Max over seeds of the per-seed mean return (latest checkpoint); NaN if none."""
    rows = _latest(rows)
    return max((float(r["mean"]) for r in rows), default=float("nan"))


def random_seeds(random_rows: list[dict]) -> tuple[int, ...]:
    """Seeds the baseline uses: RANDOM_SEEDS where any is present, else every seed."""
    seeds = {r["seed"] for r in random_rows}
    return tuple(s for s in RANDOM_SEEDS if s in seeds) or tuple(seed_sort(seeds))


def random_returns(rows: list[dict]) -> tuple[float, dict[int, int]]:
    """Random-policy return at one context from its rows -> (return, episodes per seed).

    Per seed, the mean over the episodes of every distinct row (the same row in several
    files counts once; two rows of one context in a file are both episodes of it), then
    the max over seeds, as the paper takes the best mean among its seeds. NaN if none.
    """
    episodes: dict[int, dict[tuple, list[float]]] = defaultdict(dict)
    for r in rows:
        rets = [float(x) for x in r.get("returns") or [r["mean"]]]
        episodes[r["seed"]][tuple(rets)] = rets
    means = {
        s: float(np.mean([x for rets in d.values() for x in rets]))
        for s, d in episodes.items()
    }
    counts = {s: sum(map(len, d.values())) for s, d in episodes.items()}
    return max(means.values(), default=float("nan")), counts


def expert_table(
    space, expert_rows: list[dict], random_rows: list[dict], missing_random: float = 0.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Expert keys [X, C] (docs/method.md 10.5 order, deduped, with runs), expert/random [X].

    Random returns come from random_returns over the rows of random_seeds only.
    """
    seeds = set(random_seeds(random_rows))
    by_ctx_e, by_ctx_r = defaultdict(list), defaultdict(list)
    for r in expert_rows:
        by_ctx_e[tuple(snap(r["context"]))].append(r)
    for r in random_rows:
        if r["seed"] in seeds:
            by_ctx_r[tuple(snap(r["context"]))].append(r)
    keys: list[tuple] = []
    for e in space.experts:
        k = tuple(snap(e))
        if k not in keys and by_ctx_e.get(k):
            keys.append(k)
    exp = np.array([_best_mean(by_ctx_e[k]) for k in keys], np.float64)
    rnd = np.array([random_returns(by_ctx_r.get(k, []))[0] for k in keys], np.float64)
    if np.isnan(rnd).any():
        missing = [tuple(map(float, keys[i])) for i in np.flatnonzero(np.isnan(rnd))]
        warnings.warn(
            f"no random baseline for experts {missing}; using {missing_random}",
            stacklevel=2,
        )
        rnd = np.where(np.isnan(rnd), missing_random, rnd)
    return np.asarray(keys, np.float64).reshape(-1, space.dim), exp, rnd


def nearest_expert(
    contexts: np.ndarray, keys: np.ndarray, tie: str = "first", tol: float = TIE_TOL
) -> tuple[np.ndarray, list[tuple[int, ...]]]:
    """Nearest expert idx [K] in min-max space of `contexts` [K, C], ties per k (docs/method.md 10.5)."""
    c, k = snap(contexts), snap(keys)
    lo, den = c.min(0), c.max(0) - c.min(0) + 1e-6
    d = np.sqrt(((((c - lo) / den)[:, None, :] - ((k - lo) / den)[None]) ** 2).sum(-1))
    cand = d <= d.min(1, keepdims=True) + tol  # [K, X]
    if tie == "first":
        idx = np.argmax(cand, 1)
    elif tie == "last":
        idx = cand.shape[1] - 1 - np.argmax(cand[:, ::-1], 1)
    else:
        raise ValueError(f"tie must be first|last, got {tie!r}")
    return idx, [tuple(np.flatnonzero(row).tolist()) for row in cand]


def normalize(
    returns: np.ndarray,
    contexts: np.ndarray,
    keys: np.ndarray,
    expert_return: np.ndarray,
    random_return: np.ndarray,
    tie: str = "first",
) -> np.ndarray:
    """Per-seed mean returns [S, K] -> unclipped expert-normalised scores [S, K]."""
    idx, _ = nearest_expert(contexts, keys, tie)
    rr = np.asarray(random_return, np.float64)[idx]
    with np.errstate(divide="ignore", invalid="ignore"):  # expert == random: inf
        return (np.asarray(returns, np.float64) - rr) / (
            np.asarray(expert_return)[idx] - rr
        )


@dataclasses.dataclass
class Comparison:
    """One agent group (method, seeds) scored under one comparison setting's filter."""

    setting: str
    method: str
    seeds: list[int]
    grid_index: np.ndarray  # [K] indices into space.grid()
    contexts: np.ndarray  # [K, C] snapped physical contexts
    region: np.ndarray  # [K] "I" | "E" | "I+E"
    returns: np.ndarray  # [S, K] per-seed mean returns
    scores: np.ndarray  # [S, K] expert-normalised scores (== returns when raw)
    nearest: np.ndarray  # [K] index into the expert keys (-1 when raw)
    ties: list[tuple[int, tuple[int, ...]]]  # (grid index, tied expert candidates)
    raw: bool
    steps: list[int]  # checkpoint step of each seed
    dropped_seeds: list[int]  # seeds missing some of the comparison's contexts

    def region_scores(self, region: str) -> np.ndarray:
        """Score matrix [S, K_region] of one region."""
        return self.scores[:, self.region == region]


def agent_rows(rows: list[dict], setting: str, method: str, policy: str = "sampled"):
    """Eval rows of one method trained in `setting` (mode "default": in every setting)."""
    out = []
    for r in rows:
        if r.get("policy", "sampled") != policy or r.get("setting") == "specific":
            continue
        ok = method == "default" or r.get("setting") == setting  # default: any
        if ok and r.get("mode") == method:
            out.append(r)
    return _latest(out)


def score_matrix(
    rows: list[dict],
    space,
    setting: str,
    method: str,
    experts: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    tie: str = "first",
    policy: str = "sampled",
) -> Comparison | None:
    """Score one (setting, method) from eval rows of one env/obs (docs/method.md 10.3, 10.5); None if none."""
    sel = agent_rows(rows, setting, method, policy)
    if not sel:
        return None
    grid, _ = space.grid()
    lookup = {tuple(g): i for i, g in enumerate(snap(grid))}
    regions = space.regions(setting)
    per_seed: dict[int, dict[int, float]] = defaultdict(dict)
    steps: dict[int, int] = {}
    for r in sel:
        g = lookup.get(tuple(snap(r["context"])))
        if g is not None and regions[g] is not None:
            per_seed[r["seed"]][g] = float(r["mean"])
            steps[r["seed"]] = int(r.get("checkpoint_step", 0))
    if not per_seed:
        return None
    seeds = seed_sort(per_seed)
    cols = sorted(set().union(*(per_seed[s] for s in seeds)))
    keep = [s for s in seeds if all(g in per_seed[s] for g in cols)]
    if not keep:  # nobody has everything: score the contexts every seed has
        cols = sorted(set.intersection(*(set(per_seed[s]) for s in seeds)))
        keep = seeds
    if not cols:
        return None
    ret = np.array([[per_seed[s][g] for g in cols] for s in keep], np.float64)
    ctx = snap(grid[cols])
    raw = experts is None or len(experts[0]) == 0
    if raw:
        scores, nearest, cand = ret, np.full(len(cols), -1), [()] * len(cols)
    else:
        keys, er, rr = experts
        nearest, cand = nearest_expert(ctx, keys, tie)
        scores = normalize(ret, ctx, keys, er, rr, tie)
    return Comparison(
        setting=setting,
        method=method,
        seeds=keep,
        grid_index=np.asarray(cols),
        contexts=ctx,
        region=np.array([regions[g] for g in cols]),
        returns=ret,
        scores=scores,
        nearest=np.asarray(nearest),
        ties=[(g, c) for g, c in zip(cols, cand, strict=True) if len(c) > 1],
        raw=raw,
        steps=[steps[s] for s in keep],
        dropped_seeds=[s for s in seeds if s not in keep],
    )


def aggregate_matrix(
    blocks: list[np.ndarray], drop_seed_index: int | None = None
) -> np.ndarray:
    """Concatenate [S_i, K_i] blocks along tasks (paper Fig. 3) -> [min S, sum K].

    drop_seed_index (authors' like-for-like quirk, docs/method.md 10.6): delete that run
    from every block of exactly 10 runs first. Blocks are then cut to the fewest runs.
    """
    blocks = [np.asarray(b, np.float64) for b in blocks if np.size(b)]
    if drop_seed_index is not None:
        blocks = [
            np.delete(b, drop_seed_index, 0) if len(b) == 10 else b for b in blocks
        ]
    if not blocks:
        return np.zeros((0, 0))
    n = min(len(b) for b in blocks)
    return np.concatenate([b[:n] for b in blocks], axis=1)


def _summary(x: np.ndarray, reps: int, seed: int) -> dict:
    """IQM and optimality gap with CIs of one score matrix [S, K]: lo/hi stratified
    (rliable), seed_lo/seed_hi seed-level (whole agents resampled)."""
    e = interval_estimates({"x": x}, reps=reps, seed=seed)["x"]
    names = ("iqm", "lo", "hi", "og", "og_lo", "og_hi")
    rec = dict(zip(names, (*e["iqm"], *e["og"]), strict=True))
    _, rec["seed_lo"], rec["seed_hi"] = bs.seed_iqm_ci(x, reps, seed)
    return rec | dict(runs=len(x), contexts=x.shape[1])


def _poi_records(
    mats: dict, reps: int, seed: int, truncate: bool, **tags
) -> list[dict]:
    """POI and IQM difference of cRSSM over every other method in {method: [S, K]}.

    poi/lo/hi: rliable (stratified); seed_lo/seed_hi: seed-level. diff = IQM(cRSSM) -
    IQM(other) of the same (truncated) matrices, diff_lo/diff_hi from the stratified
    scheme (bootstrap.stratified_iqm_diff_ci), diff_seed_lo/diff_seed_hi seed-level.
    """
    if "crssm" not in mats:
        return []
    pairs = {m: (mats["crssm"], x) for m, x in mats.items() if m != "crssm"}
    est = poi_ci(pairs, reps, seed, truncate)
    out = []
    for m, (p, lo, hi) in est.items():
        x, y = cut(*pairs[m], truncate)
        _, s_lo, s_hi = bs.seed_poi_ci(x, y, reps, seed)
        d, d_lo, d_hi = bs.stratified_iqm_diff_ci(x, y, reps, seed)
        _, ds_lo, ds_hi = bs.seed_iqm_diff_ci(x, y, reps, seed)
        out.append(
            dict(tags, vs=m, poi=p, lo=lo, hi=hi, seed_lo=s_lo, seed_hi=s_hi)
            | dict(diff=d, diff_lo=d_lo, diff_hi=d_hi)
            | dict(diff_seed_lo=ds_lo, diff_seed_hi=ds_hi)
        )
    return out


def summarize(
    comps: dict[tuple, Comparison],
    reps: int = 2000,
    seed: int = 0,
    drop_seed_index: int | None = None,
) -> dict[str, list[dict]]:
    """{(env, obs, setting, method): Comparison} -> records: cells, poi, aggregate(_poi).

    Every interval comes twice: lo/hi from rliable's stratified bootstrap (the paper's)
    and seed_lo/seed_hi from the seed-level one (bootstrap.py). A row of an aggregate
    matrix joins the blocks' runs at one seed position (for the default method one
    agent scored in every setting), so the seed-level bootstrap resamples it whole.

    Per-setting POI truncates to the smaller run count; the aggregate (per obs and
    region over all envs x settings, envs without experts left out unless all lack
    them) does not, like the authors' notebook.
    """
    out = {k: [] for k in ("cells", "poi", "aggregate", "aggregate_poi")}
    for (e, o, s, m), c in comps.items():
        for r in REGIONS:
            if c.region_scores(r).size:
                rec = dict(env=e, obs=o, setting=s, method=m, region=r, raw=c.raw)
                out["cells"].append(rec | _summary(c.region_scores(r), reps, seed))
    normed = {k[0] for k, c in comps.items() if not c.raw} or {k[0] for k in comps}
    for o in dict.fromkeys(k[1] for k in comps):
        for r in REGIONS:
            for e, s in dict.fromkeys((k[0], k[2]) for k in comps if k[1] == o):
                mats = {
                    k[3]: c.region_scores(r)
                    for k, c in comps.items()
                    if k[:3] == (e, o, s)
                }
                mats = {m: x for m, x in mats.items() if x.size}
                tags = dict(env=e, obs=o, setting=s, region=r)
                out["poi"] += _poi_records(mats, reps, seed, True, **tags)
            # Every method is aggregated over the same (env, setting) blocks, so the
            # POI compares like with like: the default agent is scored in every
            # setting, the others only in those they were trained in.
            have = [
                {
                    (k[0], k[2])
                    for k, c in comps.items()
                    if k[1] == o and k[3] == m and k[0] in normed
                    if c.region_scores(r).size
                }
                for m in METHODS
            ]
            common = set.intersection(*[h for h in have if h] or [set()])
            mats = {}
            for m in METHODS:
                blocks = [
                    c.region_scores(r)
                    for k, c in comps.items()
                    if k[1] == o and k[3] == m and (k[0], k[2]) in common
                ]
                if (x := aggregate_matrix(blocks, drop_seed_index)).size:
                    mats[m] = x
            for m, x in mats.items():
                rec = dict(obs=o, region=r, method=m)
                out["aggregate"].append(rec | _summary(x, reps, seed))
            out["aggregate_poi"] += _poi_records(
                mats, reps, seed, False, obs=o, region=r
            )
    return out
