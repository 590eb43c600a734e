"""Seed-level (cluster) and vectorised stratified bootstraps of IQM, IQM differences and
P(X > Y) (docs/method.md 10.6).

A row of a score matrix [S, K] is one agent: one seed trained once and evaluated at
every context, so its K scores share that seed's luck. rliable's stratified bootstrap
resamples the runs of each context independently, as if the S x K scores were
independent draws; where seeds differ as a whole its intervals are too narrow. The
seed-level bootstrap resamples whole rows, each with all its contexts' scores.

Every interval is a 95 % percentile interval (numpy's linear percentiles, as arch
computes rliable's). Each function draws from its own ``np.random.default_rng(seed)``,
x's indices before y's, so results are reproducible and one quantity's interval never
depends on which others were computed; the global numpy random state is not used.
"""

from __future__ import annotations

import numpy as np

LEVEL = 95.0  # percent


def _matrix(x) -> np.ndarray:
    x = np.asarray(x, np.float64)
    if x.ndim != 2 or not x.size:
        raise ValueError(f"need a non-empty [runs, contexts] matrix, got {x.shape}")
    return x


def _interval(point: float, boot: np.ndarray) -> tuple[float, float, float]:
    lo, hi = np.percentile(boot, [(100 - LEVEL) / 2, (100 + LEVEL) / 2])
    return float(point), float(lo), float(hi)


def iqm_rows(x: np.ndarray) -> np.ndarray:
    """IQM [R] of each row of x [R, n]: the 25 % trimmed mean, as scipy.stats.trim_mean."""
    x = np.asarray(x, np.float64)
    n = x.shape[-1]
    lo = int(0.25 * n)
    part = np.partition(x, (lo, n - lo - 1), axis=-1)
    return part[..., lo : n - lo].mean(-1)


def iqm(x: np.ndarray) -> float:
    """IQM of all entries of x [S, K] (rliable's aggregate_iqm)."""
    return float(iqm_rows(np.ravel(x)[None])[0])


def _seed_iqms(x: np.ndarray, rng, reps: int) -> np.ndarray:
    """IQMs [reps] of x [S, K] with its rows resampled."""
    idx = rng.integers(0, len(x), (reps, len(x)))
    return iqm_rows(x[idx].reshape(reps, -1))


def _stratified_iqms(x: np.ndarray, rng, reps: int) -> np.ndarray:
    """IQMs [reps] of x [S, K] with each context's rows resampled independently."""
    s, k = x.shape
    idx = rng.integers(0, s, (reps, s, k))
    return iqm_rows(x[idx, np.arange(k)].reshape(reps, -1))


def seed_iqm_ci(x, reps: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """x [S, K] -> (IQM, lo, hi): 95 % CI resampling whole rows (agents) of x."""
    x = _matrix(x)
    return _interval(iqm(x), _seed_iqms(x, np.random.default_rng(seed), reps))


def stratified_iqm_ci(x, reps: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """x [S, K] -> (IQM, lo, hi): rliable's stratified scheme (rows resampled within
    each context), vectorised; same distribution as intervals.iqm_ci, other draws."""
    x = _matrix(x)
    return _interval(iqm(x), _stratified_iqms(x, np.random.default_rng(seed), reps))


def seed_iqm_diff_ci(
    x, y, reps: int = 2000, seed: int = 0
) -> tuple[float, float, float]:
    """IQM(x) - IQM(y) of x [N, K], y [M, K] -> (diff, lo, hi): the rows of x and the
    rows of y resampled independently."""
    x, y = _matrix(x), _matrix(y)
    rng = np.random.default_rng(seed)
    boot = _seed_iqms(x, rng, reps) - _seed_iqms(y, rng, reps)
    return _interval(iqm(x) - iqm(y), boot)


def stratified_iqm_diff_ci(
    x, y, reps: int = 2000, seed: int = 0
) -> tuple[float, float, float]:
    """IQM(x) - IQM(y) of x [N, K], y [M, K] -> (diff, lo, hi): rliable's stratified
    scheme (each context's rows of x, and of y, resampled independently), vectorised."""
    x, y = _matrix(x), _matrix(y)
    rng = np.random.default_rng(seed)
    boot = _stratified_iqms(x, rng, reps) - _stratified_iqms(y, rng, reps)
    return _interval(iqm(x) - iqm(y), boot)


def _counts(idx: np.ndarray, n: int) -> np.ndarray:
    """Row indices [R, n] -> how often each row was drawn [R, n]."""
    flat = idx + n * np.arange(len(idx))[:, None]
    return np.bincount(flat.ravel(), minlength=len(idx) * n).reshape(-1, n)


def win_rates(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """[N, M]: per pair of rows, the mean over contexts of 1(x > y) + 1/2 1(x = y)."""
    x, y = _matrix(x)[:, None], _matrix(y)[None]
    return ((x > y) + 0.5 * (x == y)).mean(-1)


def seed_poi_ci(x, y, reps: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """P(X > Y) of x [N, K], y [M, K] (rliable's POI) -> (POI, lo, hi): the rows of x
    and the rows of y resampled independently."""
    w = win_rates(x, y)
    n, m = w.shape
    rng = np.random.default_rng(seed)
    cx = _counts(rng.integers(0, n, (reps, n)), n)
    cy = _counts(rng.integers(0, m, (reps, m)), m)
    # The context mean of the Mann-Whitney statistic over a resample is the mean of
    # w over its row pairs: w weighted by how often each row of x and of y was drawn.
    boot = np.einsum("ri,ij,rj->r", cx, w, cy) / (n * m)
    return _interval(w.mean(), boot)
