"""Benchmark: batched MJX Walker / CartPole control steps/s vs C MuJoCo, renderer images/s.

Usage (repo root): python -m bench.envs --batches 16,64,256,1024,4096,8192 --steps 100

Prints a table and writes bench/results/envs-<platform>-<date>.json. Compile time is
measured separately (lower + compile) from the steady state (median of --repeats
timed calls after one warm-up call). Not a test.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import os
import platform
import statistics
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# `python bench/<script>.py`: the repository first (bench/envs.py is not envs).
sys.path.insert(0, ROOT)

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from mujoco import rollout as mj_rollout  # noqa: E402

from bench.common import git_commit, parse_options  # noqa: E402
from envs.episode import make_env  # noqa: E402
from mjx_dreamer.config.options import opt  # noqa: E402

SUBSTEPS = {"walker": 10, "cartpole": 1}  # C physics steps per control step


def _physics(name: str):
    if name == "walker":
        from envs import walker

        return walker.make_physics(), walker.make_mj_model()
    from envs import cartpole

    return cartpole.make_physics("mjx"), cartpole.make_mj_model()


def _random_action(physics, key):
    if physics.discrete:
        i = jax.random.randint(key, (), 0, physics.action_size)
        return jax.nn.one_hot(i, physics.action_size, dtype=jnp.float32)
    return jax.random.uniform(key, (physics.action_size,), minval=-1.0, maxval=1.0)


def _timed(fn, args, repeats: int):
    """(compile_s, [run_s...]) of jitted fn(*args) -> args (state carried over)."""
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    compile_s = time.perf_counter() - t0
    args = jax.block_until_ready(compiled(*args))  # warm-up
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        args = jax.block_until_ready(compiled(*args))
        runs.append(time.perf_counter() - t0)
    return compile_s, runs


def bench_mjx(name, batch, steps, repeats, mode):
    """MJX control steps/s for `batch` envs (mode env: episodic wrapper; physics: raw)."""
    physics, _ = _physics(name)
    env = make_env(physics)
    contexts = jnp.broadcast_to(jnp.asarray(physics.contexts.defaults), (batch, 2))
    keys = jax.random.split(jax.random.key(0), batch)

    if mode == "env":
        init = jax.jit(jax.vmap(lambda k, c: env.reset(k, c[None])))(keys, contexts)

        def one(state, key):
            def body(s, k):
                return env.step(s, _random_action(physics, k)), None

            return jax.lax.scan(body, state, jax.random.split(key, steps))[0]
    else:
        init = (jax.jit(jax.vmap(physics.reset))(keys, contexts), contexts)

        def one(state, key):
            def body(s, k):
                data, ctx = s
                data = physics.step(data, _random_action(physics, k), ctx)[0]
                return (data, ctx), None

            return jax.lax.scan(body, state, jax.random.split(key, steps))[0]

    def run(state, keys):
        state = jax.vmap(one)(state, keys)
        return state, jax.vmap(lambda k: jax.random.fold_in(k, 1))(keys)

    compile_s, runs = _timed(run, (init, keys), repeats)
    return compile_s, batch * steps / statistics.median(runs)


def bench_render(name, batch, repeats):
    """Images/s of the env's pure-JAX renderer over `batch` reset states."""
    physics, _ = _physics(name)
    contexts = jnp.broadcast_to(jnp.asarray(physics.contexts.defaults), (batch, 2))
    keys = jax.random.split(jax.random.key(0), batch)
    data = jax.jit(jax.vmap(physics.reset))(keys, contexts)

    def run(data, ctx, acc):
        # A checksum over every pixel, so XLA cannot drop (or slice) the rendering.
        imgs = jax.vmap(physics.render)(data, ctx)
        return data, ctx, acc + jnp.sum(imgs, dtype=jnp.int32)

    compile_s, runs = _timed(run, (data, contexts, jnp.zeros((), jnp.int32)), repeats)
    return compile_s, batch / statistics.median(runs)


def bench_c(name, batch, repeats, threads, budget):
    """C MuJoCo `mujoco.rollout` control steps/s (physics steps / substeps)."""
    _, m = _physics(name)
    sub = SUBSTEPS[name]
    # C cost is linear in batch x steps: run ~budget physics steps whatever the batch
    # (at least one control step), so small batches are not overhead-bound.
    nstep = int(np.clip(budget // batch // sub * sub, sub, 2000 * sub))
    rng = np.random.default_rng(0)
    d = mujoco.MjData(m)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state0 = np.empty((batch, mujoco.mj_stateSize(m, spec)))
    for i in range(batch):
        mujoco.mj_resetData(m, d)
        lo, hi = np.where(m.jnt_limited[:, None], m.jnt_range, [[-0.1, 0.1]]).T
        d.qpos[:] = rng.uniform(lo, hi)
        mujoco.mj_forward(m, d)
        mujoco.mj_getState(m, d, state0[i], spec)
    ctrl = rng.uniform(-1, 1, (batch, nstep // sub, 1, m.nu))
    ctrl = np.broadcast_to(ctrl, (batch, nstep // sub, sub, m.nu))
    ctrl = np.ascontiguousarray(ctrl.reshape(batch, nstep, m.nu))
    datas = [mujoco.MjData(m) for _ in range(threads)]
    runs = []
    for _ in range(repeats + 1):  # first call warms the thread pool
        t0 = time.perf_counter()
        mj_rollout.rollout(m, datas, state0, ctrl)
        runs.append(time.perf_counter() - t0)
    return batch * nstep / sub / statistics.median(runs[1:])


@dataclasses.dataclass(frozen=True)
class Options:
    envs: str = opt("walker,cartpole", "envs to time, comma-separated")
    batches: str = opt("16,64,256,1024,4096,8192", "batch sizes, comma-separated")
    steps: int = opt(100, "control steps per timed call")
    repeats: int = opt(3, "timed calls after one warm-up call (median)")
    modes: str = opt("env,physics", "MJX variants: env,physics")
    c_threads: int = opt(os.cpu_count() or 1, "threads of the C MuJoCo rollout")
    c_budget: int = opt(400_000, "C physics steps per call")
    no_c: bool = opt(False, "skip the C MuJoCo rollout")
    no_render: bool = opt(False, "skip the renderer")
    out: str = opt(os.path.join(ROOT, "bench", "results"), "folder of the JSON")
    suffix: str = opt("", "appended to the JSON file name")


def main(argv=None):
    args = parse_options(Options, argv, __doc__).options
    batches = [int(b) for b in args.batches.split(",")]
    modes = [m for m in args.modes.split(",") if m]
    try:
        from envs import render

        has_render = hasattr(render, "walker_frame") and not args.no_render
    except ImportError:
        has_render = False

    now = datetime.datetime.now(datetime.UTC)
    backend = jax.default_backend()
    meta = dict(
        command=" ".join([os.path.basename(sys.executable)] + sys.argv),
        git_commit=git_commit(),
        device=jax.devices()[0].device_kind,
        n_devices=jax.device_count(),
        platform=backend,
        host=dict(
            machine=platform.machine(),
            cpus=os.cpu_count(),
            python=platform.python_version(),
        ),
        versions=dict(jax=jax.__version__, mujoco=mujoco.__version__),
        date=now.isoformat(timespec="seconds"),
        steps=args.steps,
        repeats=args.repeats,
        notes="walker: 1 control step = 10 physics steps; cartpole: 1 = 1. "
        "mjx_env includes the episodic wrapper (reset branch computed every step); "
        "mjx_physics is the raw Physics.step; compile_s = lower + compile of one "
        "timed call; rates are medians over repeats.",
    )
    os.makedirs(args.out, exist_ok=True)
    fname = f"envs-{backend}-{now.date().isoformat()}{args.suffix}.json"
    path = os.path.join(args.out, fname)

    rows = []
    header = f"{'env':9s} {'what':14s} {'batch':>6s} {'compile s':>9s} {'per s':>12s}"
    print(header, "\n" + "-" * len(header), flush=True)

    def emit(env, what, batch, compile_s, rate, unit):
        rows.append(
            dict(
                env=env,
                what=what,
                batch=batch,
                compile_s=compile_s,
                rate=rate,
                unit=unit,
            )
        )
        c = "-" if compile_s is None else f"{compile_s:9.1f}"
        print(
            f"{env:9s} {what:14s} {batch:6d} {c:>9s} {rate:12,.0f} {unit}", flush=True
        )
        # Rewritten after every row so a run cut off by a time limit keeps its rows.
        with open(path, "w") as f:
            json.dump(dict(meta, results=rows), f, indent=1)

    for name in args.envs.split(","):
        for b in batches:
            for mode in modes:
                comp, rate = bench_mjx(name, b, args.steps, args.repeats, mode)
                emit(name, f"mjx_{mode}", b, comp, rate, "control steps/s")
            if not args.no_c:
                rate = bench_c(name, b, args.repeats, args.c_threads, args.c_budget)
                emit(
                    name,
                    f"c_rollout_x{args.c_threads}",
                    b,
                    None,
                    rate,
                    "control steps/s",
                )
            if has_render:
                comp, rate = bench_render(name, b, args.repeats)
                emit(name, "render", b, comp, rate, "images/s")

    print("wrote", path)


if __name__ == "__main__":
    main()
