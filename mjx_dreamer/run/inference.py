"""Host side of context=inferred: evaluate a run's agents on the grid with the context
inferred from each episode (mjx_dreamer/infer.py) and write infer.jsonl.

The rows are eval.jsonl rows (same keys, so scoring.py scores them) plus
``"context_source": "inferred"``, the inference choices and the estimates; they go to
their own file, so eval.jsonl and every given-context score stay as they are.
"""

from __future__ import annotations

import json
import os
import time
import warnings

import jax
import numpy as np

from envs.render import SIZE
from mjx_dreamer.loop import infer, sharding
from mjx_dreamer.loop.evaluate import make_evaluate
from mjx_dreamer.run import files, lock, rundir
from mjx_dreamer.run.agents import load_run
from mjx_dreamer.run.evaluation import _rows, grid_indexer

INFER_FILE = "infer.jsonl"


def denormalize(space, x: np.ndarray) -> np.ndarray:
    """Normalised [..., C] -> physical [..., C] (inverse of ContextSpace.normalize)."""
    lo, hi = np.asarray(space.train_lo), np.asarray(space.train_hi)
    return lo + (np.asarray(x, np.float64) + 1.0) * (hi - lo) / 2.0


def _nan_list(x: np.ndarray, digits: int = 4) -> list:
    """Array -> nested lists with NaN as None (JSON null)."""
    x = np.asarray(x, np.float64).round(digits)
    return np.where(np.isnan(x), None, x).tolist()


def estimate_fields(space, true_ctx, at, end, record_steps) -> dict:
    """Per-row estimate fields: true [C], at [E, S, C], end [E, C] (normalised)."""
    true_n = np.asarray(space.normalize(np.asarray(true_ctx, np.float32)), np.float64)
    err_at = np.abs(np.asarray(at, np.float64) - true_n)  # [E, S, C]
    err_end = np.abs(np.asarray(end, np.float64) - true_n)
    phys_at = denormalize(space, at)
    with warnings.catch_warnings():  # a step count no episode reached: NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        mean_at = np.nanmean(err_at, 0)  # [S, C] over the episodes that got there
    scale = (np.asarray(space.train_hi) - np.asarray(space.train_lo)) / 2.0
    return {
        "context_norm": true_n.round(6).tolist(),
        "estimate_steps": list(record_steps),
        "estimate_norm": _nan_list(at),
        "estimate": _nan_list(phys_at),
        "estimate_end_norm": _nan_list(end),
        "estimate_end": _nan_list(denormalize(space, end)),
        "error_norm": _nan_list(mean_at),
        "error": _nan_list(mean_at * scale),
        "error_end_norm": _nan_list(err_end.mean(0)),
        "error_end": _nan_list(err_end.mean(0) * scale),
    }


def evaluate_inferred(
    run_dir: str,
    episodes: int = 50,
    deterministic: bool = False,
    seed: int = 0,
    spec: infer.InferSpec | None = None,
) -> dict:
    """Evaluate every agent of a run on the 84-context grid with the context inferred,
    holding the run directory's lock."""
    with lock.locked(run_dir, "evaluation", enabled=sharding.is_main()):
        return _evaluate_inferred(run_dir, episodes, deterministic, seed, spec)


def _evaluate_inferred(run_dir, episodes, deterministic, seed, spec) -> dict:
    spec = infer.check_spec(spec or infer.InferSpec())
    rundir.check_inferable(run_dir)
    run = load_run(run_dir)
    cfg, env, specs, meta = run.cfg, run.env, run.specs, run.meta
    space = env.contexts
    grid, grid_index = grid_indexer(space)
    cands = infer.agent_candidates(space, [s.setting for s in specs], spec.points)
    if spec.chunk == 0:  # as many candidates per pass as fit (loop/infer.py)
        rows = len(specs) * grid.shape[0] * episodes
        image = (SIZE, SIZE, 3) if cfg.env.obs == "pixels" else ()
        spec = spec._replace(chunk=infer.fitting_chunk(rows, cands.shape[1], image))
    contexts = np.broadcast_to(grid, (len(specs), *grid.shape))
    keys = jax.random.split(jax.random.PRNGKey(seed), len(specs))
    fallback = space.normalize(np.asarray(space.defaults, np.float32))
    policy = infer.make_inferred_policy(run.agent, spec, fallback, deterministic)
    evaluate = make_evaluate(
        env, run.agent, episodes, deterministic, mesh=run.mesh, infer=policy
    )
    t0 = time.time()
    out = sharding.to_host(evaluate(run.params, contexts, keys, cands))
    seconds = time.time() - t0
    choices = dict(spec._asdict(), candidates=int(cands.shape[1]))
    choices["record_steps"] = list(spec.record_steps)
    rows = []
    for g, s in enumerate(specs):
        base = {
            "env": cfg.env.name,
            "obs": cfg.env.obs,
            "mode": cfg.mode,
            "setting": s.setting,
            "seed": s.seed,
            "checkpoint_step": int(meta["env_steps"]),
            "policy": "deterministic" if deterministic else "sampled",
            "context_source": "inferred",
            "infer": choices,
            "inferred_dims": list(infer.VARIED[s.setting]),
        }
        mine = _rows(base, contexts[g], out.returns[g], out.lengths[g], grid_index)
        for k, row in enumerate(mine):
            row.update(
                estimate_fields(
                    space,
                    contexts[g, k],
                    out.estimates.at[g, k],
                    out.estimates.end[g, k],
                    spec.record_steps,
                )
            )
        rows += mine
    text = "".join(json.dumps(r, sort_keys=True) + "\n" for r in rows)
    if sharding.is_main():
        files.atomic_write(os.path.join(run_dir, INFER_FILE), text.encode())
    return {
        "run_dir": run_dir,
        "agents": len(specs),
        "contexts": contexts.shape[1],
        "episodes": episodes,
        "candidates": int(cands.shape[1]),
        "chunk": spec.chunk,
        "seconds": seconds,
        "rows": len(rows),
    }
