"""Wall time of the zero-shot grid (84 contexts x E episodes x full episodes) for G agents.

    python -m bench.eval --env walker --agents 1,10 --episodes 50 [key=value ...]

Agents are freshly initialised (the policy's compute does not depend on training).
Prints a table and writes bench/results/eval-<platform>-<date>.json.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# `python bench/<script>.py`: the repository first (bench/envs.py is not envs).
sys.path.insert(0, ROOT)

import jax  # noqa: E402
import numpy as np  # noqa: E402

import envs  # noqa: E402
from bench.common import parse_options, refusing_bad_input, write_result  # noqa: E402
from mjx_dreamer import config as C  # noqa: E402
from mjx_dreamer.agent.dreamer import make_agent  # noqa: E402
from mjx_dreamer.config.options import opt  # noqa: E402
from mjx_dreamer.loop.evaluate import make_evaluate  # noqa: E402


def measure(cfg: C.Config, env, agents: int, episodes: int, steps: int | None) -> dict:
    agent = make_agent(
        cfg.model,
        cfg.mode,
        env.obs_size,
        env.action_size,
        env.discrete,
        env.pixels,
        env.contexts.dim,
    )
    states = jax.jit(jax.vmap(agent.init))(
        jax.random.split(jax.random.PRNGKey(0), agents)
    )
    grid, _ = env.contexts.grid()
    contexts = np.broadcast_to(grid, (agents, *grid.shape))
    keys = jax.random.split(jax.random.PRNGKey(1), agents)
    evaluate = make_evaluate(env, agent, episodes, steps=steps)
    t0 = time.time()
    compiled = evaluate.lower(states, contexts, keys).compile()
    compile_s = time.time() - t0
    t0 = time.time()
    out = jax.block_until_ready(compiled(states, contexts, keys))
    run_s = time.time() - t0
    n_steps = steps or env.episode_length
    return {
        "agents": agents,
        "contexts": grid.shape[0],
        "episodes": episodes,
        "steps": n_steps,
        "compile_s": compile_s,
        "run_s": run_s,
        "env_steps_per_s": agents * grid.shape[0] * episodes * n_steps / run_s,
        "mean_return": float(np.asarray(out.returns).mean()),
    }


@dataclasses.dataclass(frozen=True)
class Options:
    env: str = opt("walker", "the env preset (env=...)")
    agents: str = opt("1,10", "agent counts G to time, comma-separated")
    episodes: int = opt(50, "episodes per context")
    steps: int = opt(0, "cap episode length (CPU runs; 0: full episodes)")
    out: str = opt(os.path.join(os.path.dirname(__file__), "results"), "JSON folder")


def main() -> None:
    got = parse_options(Options, None, __doc__, rest=True)
    args, overrides = got.options, got.rest
    with refusing_bad_input():
        cfg = C.parse([f"env={args.env}", *overrides])
    env = envs.from_config(cfg.env)
    dev = jax.devices()[0]
    rows = [
        measure(cfg, env, int(g), args.episodes, args.steps or None)
        for g in args.agents.split(",")
    ]
    print(
        f"device: {dev.device_kind}  env: {args.env}  config: {' '.join(overrides) or 'paper'}"
    )
    print(
        f"{'agents':>6} {'contexts':>8} {'episodes':>8} {'steps':>6} {'compile s':>9} "
        f"{'run s':>8} {'env st/s':>10}"
    )
    for r in rows:
        print(
            f"{r['agents']:>6} {r['contexts']:>8} {r['episodes']:>8} {r['steps']:>6} "
            f"{r['compile_s']:>9.1f} {r['run_s']:>8.1f} {r['env_steps_per_s']:>10.0f}"
        )
    path = write_result(args.out, f"eval-{args.env}", dev, {"rows": rows})
    print("wrote", path)


if __name__ == "__main__":
    main()
