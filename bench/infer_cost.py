"""Cost of context inference per evaluation step: given context vs K candidates.

    python bench/infer_cost.py --env cartpole --points 5,11,21 --episodes 10 --steps 100 \
        mode=crssm model=cpu

One freshly initialised agent (the compute does not depend on training), the 84-context
grid x E episodes, T steps; times the second (compiled) call of the given-context and of
each inferred-context program. Prints a table and writes bench/results/infer-cost-*.json.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import jax  # noqa: E402
import numpy as np  # noqa: E402

import envs  # noqa: E402
from bench.common import parse_options, refusing_bad_input, write_result  # noqa: E402
from mjx_dreamer import config as C  # noqa: E402
from mjx_dreamer.agent.dreamer import make_agent  # noqa: E402
from mjx_dreamer.config.options import opt  # noqa: E402
from mjx_dreamer.loop import infer  # noqa: E402
from mjx_dreamer.loop.evaluate import make_evaluate  # noqa: E402


def _time(fn, *args, repeats: int) -> tuple[float, float]:
    """(compile + first call s, best of `repeats` compiled calls s)."""
    t0 = time.time()
    jax.block_until_ready(fn(*args))
    first = time.time() - t0
    best = float("inf")
    for _ in range(repeats):
        t0 = time.time()
        jax.block_until_ready(fn(*args))
        best = min(best, time.time() - t0)
    return first, best


@dataclasses.dataclass(frozen=True)
class Options:
    env: str = opt("cartpole", "the env preset (env=...)")
    setting: str = opt("single_1", "the training setting the candidates vary")
    points: str = opt("5,11,21", "candidates per context dimension, comma-separated")
    episodes: int = opt(10, "episodes per context")
    steps: int = opt(100, "steps per episode")
    repeats: int = opt(2, "timed compiled calls (best)")
    suffix: str = opt("", "appended to the JSON file name")
    out: str = opt(os.path.join(os.path.dirname(__file__), "results"), "JSON folder")


def main() -> None:
    got = parse_options(Options, None, __doc__, rest=True)
    args, overrides = got.options, got.rest
    with refusing_bad_input():
        cfg = C.parse([f"env={args.env}", *overrides])
    env = envs.make(cfg.env.name, cfg.env.obs, cfg.env.dynamics)
    space = env.contexts
    agent = make_agent(
        cfg.model,
        cfg.mode,
        env.obs_size,
        env.action_size,
        env.discrete,
        env.pixels,
        space.dim,
    )
    state = jax.jit(jax.vmap(agent.init))(jax.random.PRNGKey(0)[None])
    grid, _ = space.grid()
    contexts = grid[None]
    keys = jax.random.PRNGKey(1)[None]
    n_steps = len(grid) * args.episodes * args.steps  # env steps per call
    rows = []
    given = make_evaluate(env, agent, args.episodes, steps=args.steps)
    first, best = _time(given, state, contexts, keys, repeats=args.repeats)
    rows.append(dict(candidates=0, first_s=first, run_s=best))
    fallback = space.normalize(np.asarray(space.defaults, np.float32))
    for p in map(int, args.points.split(",")):
        cands = infer.agent_candidates(space, [args.setting], p)
        policy = infer.make_inferred_policy(agent, infer.InferSpec(points=p), fallback)
        ev = make_evaluate(env, agent, args.episodes, steps=args.steps, infer=policy)
        first, best = _time(ev, state, contexts, keys, cands, repeats=args.repeats)
        rows.append(dict(candidates=int(cands.shape[1]), first_s=first, run_s=best))
    for r in rows:
        r["us_per_env_step"] = 1e6 * r["run_s"] / n_steps
        r["vs_given"] = r["run_s"] / rows[0]["run_s"]
    dev = jax.devices()[0]
    print(
        f"device: {dev.device_kind}  env: {args.env}  setting: {args.setting}  "
        f"{len(grid)} contexts x {args.episodes} episodes x {args.steps} steps  "
        f"config: {' '.join(overrides) or 'paper'}"
    )
    print(f"{'K':>4} {'first s':>8} {'run s':>8} {'us/env step':>12} {'x given':>8}")
    for r in rows:
        print(
            f"{r['candidates']:>4} {r['first_s']:>8.2f} {r['run_s']:>8.3f} "
            f"{r['us_per_env_step']:>12.2f} {r['vs_given']:>8.2f}"
        )
    payload = dict(
        env=args.env,
        setting=args.setting,
        contexts=len(grid),
        episodes=args.episodes,
        steps=args.steps,
        overrides=overrides,
        rows=rows,
    )
    name = f"infer-cost-{args.env}{args.suffix}"
    print("wrote", write_result(args.out, name, dev, payload))


if __name__ == "__main__":
    main()
