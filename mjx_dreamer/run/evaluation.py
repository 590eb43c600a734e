"""Host side of evaluation: load a run's agent file, evaluate the grid, write eval.jsonl."""

from __future__ import annotations

import dataclasses
import json
import os
import time

import jax
import numpy as np

from mjx_dreamer import config as C
from mjx_dreamer.agent.context import method
from mjx_dreamer.config import RANDOM_SEEDS
from mjx_dreamer.loop import sharding
from mjx_dreamer.loop.evaluate import make_evaluate
from mjx_dreamer.run import files, lock
from mjx_dreamer.run.agents import load_run
from mjx_dreamer.run.rundir import EVAL_FILE

# Built evaluation programs by (config, options): evaluating several runs of one config
# (eval.py run_a run_b, the study's programs) traces and compiles each program once.
_PROGRAMS: dict[tuple, object] = {}


def _program(run, episodes: int, deterministic: bool, random_policy: bool, mesh):
    """make_evaluate for this run's config, built once per process."""
    cfg = dataclasses.replace(run.cfg, run_dir="", resume="")
    devices = None if mesh is None else tuple(d.id for d in mesh.devices.flat)
    key = (C.dumps(cfg), episodes, deterministic, random_policy, devices)
    if key not in _PROGRAMS:
        if len(_PROGRAMS) >= 8:
            _PROGRAMS.pop(next(iter(_PROGRAMS)))
        _PROGRAMS[key] = make_evaluate(
            run.env, run.agent, episodes, deterministic, random_policy, mesh=mesh
        )
    return _PROGRAMS[key]


def grid_indexer(space):
    """(grid [84, C], index(ctx) -> (grid row or -1, its changed dims or None))."""
    grid, changed = space.grid()

    def grid_index(ctx):
        hit = np.where(np.all(np.isclose(grid, ctx, atol=1e-6), axis=1))[0]
        return (int(hit[0]), list(changed[hit[0]])) if len(hit) else (-1, None)

    return grid, grid_index


def _rows(base: dict, contexts, returns, lengths, grid_index) -> list[dict]:
    out = []
    for k, ctx in enumerate(contexts):
        r, n = np.asarray(returns[k], np.float64), np.asarray(lengths[k])
        idx, changed = grid_index(ctx)
        out.append(
            {
                **base,
                "context": [float(c) for c in ctx],
                "context_index": idx,
                "changed": changed,
                "returns": r.round(4).tolist(),
                "lengths": n.tolist(),
                "mean": float(r.mean()),
                "std": float(r.std()),
                "min": float(r.min()),
                "max": float(r.max()),
            }
        )
    return out


def evaluate_run(
    run_dir: str,
    episodes: int = 50,
    deterministic: bool = False,
    random_baseline: bool = True,
    seed: int = 0,
) -> dict:
    """Evaluate every agent of a run on the 84-context grid (experts: their own context),
    holding the run directory's lock."""
    with lock.locked(run_dir, "evaluation", enabled=sharding.is_main()):
        return _evaluate_run(run_dir, episodes, deterministic, random_baseline, seed)


def _evaluate_run(
    run_dir: str, episodes: int, deterministic: bool, random_baseline: bool, seed: int
) -> dict:
    run = load_run(run_dir)
    cfg, env, specs, meta = run.cfg, run.env, run.specs, run.meta
    space = env.contexts
    grid, grid_index = grid_indexer(space)
    experts_only = all(s.setting == "specific" for s in specs)
    if experts_only:
        contexts = np.asarray([[s.context] for s in specs], np.float32)  # [G, 1, C]
    else:
        contexts = np.broadcast_to(grid, (len(specs), *grid.shape))  # [G, 84, C]
    key = jax.random.PRNGKey(seed)
    keys = jax.random.split(key, len(specs))
    evaluate = _program(run, episodes, deterministic, False, run.mesh)
    t0 = time.time()
    out = sharding.to_host(evaluate(run.params, contexts, keys))
    seconds = time.time() - t0
    policy = "deterministic" if deterministic else "sampled"
    rows = []
    for g, spec in enumerate(specs):
        base = {
            "env": cfg.env.name,
            "obs": cfg.env.obs,
            "mode": method(cfg.mode, spec.setting),
            "setting": spec.setting,
            "seed": spec.seed,
            "checkpoint_step": int(meta["env_steps"]),
            "policy": policy,
        }
        rows += _rows(base, contexts[g], out.returns[g], out.lengths[g], grid_index)
    if random_baseline:
        rows += _random_rows(run, episodes, seed, grid_index)
    text = "".join(json.dumps(r, sort_keys=True) + "\n" for r in rows)
    # Atomic replace: a second evaluation replaces the file, a killed one leaves the old.
    if sharding.is_main():  # with several processes, every one holds all rows
        files.atomic_write(os.path.join(run_dir, EVAL_FILE), text.encode())
    return {
        "run_dir": run_dir,
        "agents": len(specs),
        "contexts": contexts.shape[1],
        "episodes": episodes,
        "seconds": seconds,
        "rows": len(rows),
    }


def _random_rows(run, episodes, seed, grid_index):
    """Uniform-random policy at the 20 expert contexts for config.RANDOM_SEEDS.

    The same seeds, contexts, key and single device whatever the run's agents, obs,
    device count or evaluation seed, so every run evaluated with the same episodes=
    holds the same random rows (the report pools them).
    """
    del seed  # the agents' episodes follow seed=; the baseline does not
    experts = list(
        dict.fromkeys(tuple(map(float, c)) for c in run.env.contexts.experts)
    )
    contexts = np.asarray(experts, np.float32)
    seeds = RANDOM_SEEDS
    # The random policy never reads the agent; its state only shapes the unused carry.
    one = sharding.to_host(jax.tree.map(lambda x: x[:1], run.params))
    first = jax.tree.map(lambda x: np.repeat(x, len(seeds), 0), one)
    keys = np.stack(
        [np.asarray(jax.random.fold_in(jax.random.PRNGKey(0), s)) for s in seeds]
    )
    evaluate = _program(run, episodes, False, True, None)
    ctx = np.broadcast_to(contexts, (len(seeds), *contexts.shape))
    out = sharding.to_host(evaluate(first, ctx, keys))
    rows = []
    for i, s in enumerate(seeds):
        base = {
            "env": run.cfg.env.name,
            "obs": run.cfg.env.obs,
            "mode": "random",
            "setting": "random",
            "seed": s,
            "checkpoint_step": 0,
            "policy": "random",
        }
        rows += _rows(base, contexts, out.returns[i], out.lengths[i], grid_index)
    return rows
