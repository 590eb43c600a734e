"""rliable's IQM, optimality gap and POI with stratified-bootstrap 95% CIs (docs/method.md 10).

rliable 1.2.0 draws its bootstrap indices from the *global* ``np.random`` (its
``random_state`` argument only reaches arch), so ``_rly`` seeds the global RNG per call
and restores it afterwards; a direct rliable call reproduces ours after
``np.random.seed(seed)``. The seed-level (whole-agent) intervals are in
mjx_dreamer/analysis/bootstrap.py.
"""

from __future__ import annotations

import warnings

import numpy as np
from rliable import library as rly
from rliable import metrics


def iqm(scores: np.ndarray) -> float:
    """IQM (25 % trimmed mean of all run x task scores) of [S, K] via rliable."""
    return float(metrics.aggregate_iqm(np.asarray(scores, np.float64)))


def optimality_gap(scores: np.ndarray, gamma: float = 1.0) -> float:
    """Optimality gap mean(max(0, gamma - score)) of [S, K] via rliable."""
    return float(
        metrics.aggregate_optimality_gap(np.asarray(scores, np.float64), gamma)
    )


STATS = {"iqm": iqm, "og": optimality_gap}


def _rly(score_dict: dict, func, reps: int, seed: int):
    """rly.get_interval_estimates with the global np.random seeded (and restored)."""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        with warnings.catch_warnings():  # arch: "random_state is deprecated"
            warnings.simplefilter("ignore", FutureWarning)
            return rly.get_interval_estimates(
                score_dict, func, reps=reps, random_state=np.random.RandomState(seed)
            )
    finally:
        np.random.set_state(state)


def interval_estimates(
    scores_dict: dict[str, np.ndarray],
    stats: tuple[str, ...] = ("iqm", "og"),
    reps: int = 2000,
    seed: int = 0,
) -> dict[str, dict[str, tuple[float, float, float]]]:
    """{key: [S, K]} -> {key: {stat: (point, lo, hi)}}: stratified bootstrap 95 % percentile CIs.

    Each key is bootstrapped from seed afresh, so adding a method never moves another's CI.
    """
    func = lambda x: np.array([STATS[s](x) for s in stats])
    out = {}
    for key, x in scores_dict.items():
        p, ci = _rly({key: np.asarray(x, np.float64)}, func, reps, seed)
        out[key] = {
            s: (float(p[key][i]), float(ci[key][0, i]), float(ci[key][1, i]))
            for i, s in enumerate(stats)
        }
    return out


def iqm_ci(
    scores_dict: dict[str, np.ndarray], reps: int = 2000, seed: int = 0
) -> dict[str, tuple[float, float, float]]:
    """{key: [S, K]} -> {key: (IQM, lo, hi)} with stratified bootstrap CIs."""
    est = interval_estimates(scores_dict, ("iqm",), reps, seed)
    return {k: v["iqm"] for k, v in est.items()}


def mann_whitney(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Per-task P(X > Y) [K] = mean over pairs of 1(x > y) + 1/2 1(x = y), x [N, K], y [M, K]."""
    x, y = np.asarray(x, np.float64)[:, None], np.asarray(y, np.float64)[None]
    return ((x > y) + 0.5 * (x == y)).mean((0, 1))


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> float:
    """P(X > Y) averaged over tasks of x [N, K], y [M, K] (rliable)."""
    return float(metrics.probability_of_improvement(np.asarray(x), np.asarray(y)))


def cut(x, y, truncate: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """x [N, K], y [M, K] as float64, with truncate both cut to their first min(N, M) rows."""
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    n = min(len(x), len(y)) if truncate else None
    return x[:n], y[:n]


def poi_ci(
    pairs: dict[str, tuple[np.ndarray, np.ndarray]],
    reps: int = 2000,
    seed: int = 0,
    truncate: bool = False,
) -> dict[str, tuple[float, float, float]]:
    """{name: (x [N, K], y [M, K])} -> {name: (POI, lo, hi)}; truncate: both to min(N, M) runs.

    The point is rliable's POI; the bootstrap (rliable's StratifiedIndependentBootstrap)
    evaluates the identical vectorised Mann-Whitney mean (scipy per task is ~100x slower).
    """
    out = {}
    for name, (x, y) in pairs.items():
        x, y = cut(x, y, truncate)
        _, ci = _rly(
            {name: (x, y)},
            lambda a, b: np.array([mann_whitney(a, b).mean()]),
            reps,
            seed,
        )
        lo, hi = np.ravel(ci[name])
        out[name] = (probability_of_improvement(x, y), float(lo), float(hi))
    return out
