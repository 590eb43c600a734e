"""Where one training update's time goes: world model, imagination, heads, actor-critic.

    python -m bench.profile_update --agents 1,10 [key=value ...]

Times, for G vmapped agents (after compile): the replay sample, the posterior scan, the
world-model loss + gradient, the imagination rollout alone and with its reward /
continue / value heads, the actor loss + gradient, and the whole update. Prints a
table and writes bench/results/profile-<platform>-<date>.json.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
from collections.abc import Callable
from typing import Any, NamedTuple

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# `python bench/<script>.py`: the repository first (bench/envs.py is not envs).
sys.path.insert(0, ROOT)

from mjx_dreamer.loop.sharding import use_host_devices  # noqa: E402

use_host_devices()
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

import envs  # noqa: E402
from bench.common import parse_options, refusing_bad_input, write_result  # noqa: E402
from mjx_dreamer import config as C  # noqa: E402
from mjx_dreamer.agent import dists  # noqa: E402
from mjx_dreamer.config.options import opt  # noqa: E402
from mjx_dreamer.loop import replay as rb  # noqa: E402
from mjx_dreamer.loop.sharding import over_agents  # noqa: E402
from mjx_dreamer.loop.train_loop import make_program  # noqa: E402
from mjx_dreamer.run.agents import training_pools  # noqa: E402


def timeit(fn, *args, repeats: int) -> float:
    jax.block_until_ready(fn(*args))  # compile
    t0 = time.time()
    for _ in range(repeats):
        out = fn(*args)
    jax.block_until_ready(out)
    return (time.time() - t0) / repeats


class Prefilled(NamedTuple):
    cfg: C.Config
    program: Any
    runner: Any  # the training runner after the random-policy prefill
    sample: Callable  # (replay, key) -> one agent's batch [B, T, ...]
    batch: Any  # one sampled batch per agent [G, B, T, ...]
    keys: jax.Array  # [G] PRNG keys, one per agent


def prefilled(base: C.Config, agents: int) -> Prefilled:
    """`agents` vmapped agents with a prefilled replay and one sampled batch each."""
    cfg = dataclasses.replace(base, seeds=tuple(range(agents)), progress=False)
    env = envs.from_config(cfg.env)
    program = make_program(cfg, env)
    keys, pools = training_pools(cfg, env)
    runner = program.prefill(program.init(keys, pools))[0]
    t = cfg.train
    sample = lambda replay, key: rb.sample(replay, key, t.batch, t.length)
    ks = jax.random.split(jax.random.PRNGKey(0), agents)
    batch = over_agents(sample, program.mesh)(runner.replay, ks)
    return Prefilled(cfg, program, runner, sample, batch, ks)


def profile(base: C.Config, agents: int, repeats: int) -> dict:
    cfg, program, runner, sample, batch, ks = prefilled(base, agents)
    agent, H = program.agent, cfg.model.horizon
    mesh = program.mesh

    def wm_grad(state, batch, key):
        return jax.grad(lambda p: agent.wm.loss(p, batch, key)[0])(state.wm)

    def update(state, batch, key):
        return agent.update(state, batch, key)[0]

    def starts(state, batch, key):
        """Posterior of the batch, flattened to imagination starts [B*T] and contexts."""
        post = agent.wm.observe(state.wm, batch, key)
        flat = lambda x: jax.lax.stop_gradient(x).reshape((-1,) + x.shape[2:])
        return jax.tree.map(flat, post), flat(batch.context)

    def actor_grad(state, batch, key):
        start, ctx = starts(state, batch, key)
        n0 = jnp.ones(ctx.shape[:1])
        f = lambda a: agent.behavior.actor_loss(
            a,
            state.wm,
            state.critic,
            start,
            ctx,
            n0,
            state.retnorm_lo,
            state.retnorm_hi,
            key,
        )[0]
        return jax.grad(f)(state.actor)

    def imagine(state, batch, key, heads=False):
        start, ctx = starts(state, batch, key)
        feats = lambda s: agent.wm.features(s, ctx)
        act = lambda s, k: dists.action_sample(
            agent.behavior.policy(state.actor, feats(s)), k
        )
        states, _ = agent.wm.imagine(state.wm, start, act, ctx, H, key)
        if not heads:
            return states
        c = jnp.broadcast_to(ctx, (H + 1,) + ctx.shape)
        return (
            agent.wm.reward(state.wm, states, c),
            agent.wm.cont(state.wm, states, c),
            agent.behavior.value(state.critic, agent.wm.features(states, c)),
        )

    row = {"agents": agents}
    for name, fn, args in [
        ("sample", sample, (runner.replay, ks)),
        ("wm_observe", starts, (runner.agent, batch, ks)),
        ("wm_loss_grad", wm_grad, (runner.agent, batch, ks)),
        ("observe_imagine", imagine, (runner.agent, batch, ks)),
        (
            "+reward_cont_value",
            lambda *a: imagine(*a, heads=True),
            (runner.agent, batch, ks),
        ),
        ("actor_loss_grad", actor_grad, (runner.agent, batch, ks)),
        ("update", update, (runner.agent, batch, ks)),
    ]:
        row[name + "_ms"] = 1e3 * timeit(over_agents(fn, mesh), *args, repeats=repeats)
    return row


@dataclasses.dataclass(frozen=True)
class Options:
    agents: str = opt("1,10", "agent counts G to time, comma-separated")
    repeats: int = opt(10, "timed calls of each part")
    out: str = opt(os.path.join(os.path.dirname(__file__), "results"), "JSON folder")
    suffix: str = opt("", "appended to the JSON file name")


def main() -> None:
    got = parse_options(Options, None, __doc__, rest=True)
    args = got.options
    with refusing_bad_input():
        base = C.parse(got.rest)
    rows = [profile(base, int(g), args.repeats) for g in args.agents.split(",")]
    cols = [k for k in rows[0] if k.endswith("_ms")]
    print("agents " + " ".join(f"{c[:-3]:>16}" for c in cols) + "   (ms per call)")
    for r in rows:
        print(f"{r['agents']:>6} " + " ".join(f"{r[c]:>16.1f}" for c in cols))
    path = write_result(
        args.out,
        f"profile{args.suffix}",
        jax.devices()[0],
        {"config": C.to_dict(base), "rows": rows},
    )
    print("wrote", path)


if __name__ == "__main__":
    main()
