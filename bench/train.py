"""Training throughput: updates/s and env steps/s for 1..G vmapped agents, and update FLOPs.

    python -m bench.train --agents 1,10,40 [key=value ...]      # config overrides as train.py
    python -m bench.train --agents 5 --trace DIR ...   # and a profiler trace of one chunk

Prints a table and writes bench/results/train-<platform>-<date>.json.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# `python bench/<script>.py`: the repository first (bench/envs.py is not envs).
sys.path.insert(0, ROOT)

from mjx_dreamer.loop.sharding import use_host_devices  # noqa: E402
from mjx_dreamer.run.hostmem import use_fast_malloc  # noqa: E402

use_fast_malloc()  # as the CLI: a caching malloc for XLA's CPU buffers
use_host_devices()  # before jax: on a CPU, one XLA device per core
import jax  # noqa: E402
import numpy as np  # noqa: E402

import envs  # noqa: E402
from bench.common import (  # noqa: E402
    defaults_then,
    parse_options,
    refusing_bad_input,
    wait_for_peers,
    with_ratios,
    write_result,
)
from bench.xla_profile import module_flops  # noqa: E402
from mjx_dreamer import config as C  # noqa: E402
from mjx_dreamer.config import iters_per_chunk  # noqa: E402
from mjx_dreamer.config.options import opt  # noqa: E402
from mjx_dreamer.loop import replay as rb  # noqa: E402
from mjx_dreamer.loop.train_loop import make_program  # noqa: E402
from mjx_dreamer.run.agents import training_pools  # noqa: E402

# Dense bf16 / tf32 / fp32 peaks of the cards we may get (fraction-of-peak columns).
# JAX's default matmul precision runs fp32 matmuls on the TF32 tensor cores there.
PEAK_TFLOPS = {"H100": (989.0, 495.0, 67.0), "H200": (989.0, 495.0, 67.0)}


def compiled_update(program, runner, cfg):
    """One agent's update (batch B x T) compiled for the CPU; `runner` may be abstract."""
    one = lambda x: jax.ShapeDtypeStruct(x.shape[1:], x.dtype)
    state, replay = jax.tree.map(one, runner.agent), jax.tree.map(one, runner.replay)
    key = jax.eval_shape(lambda: jax.random.PRNGKey(0))
    t = cfg.train
    batch = jax.eval_shape(lambda r, k: rb.sample(r, k, t.batch, t.length), replay, key)
    args = (state, batch, key)
    compile_ = lambda a: jax.jit(program.agent.update).lower(*a).compile()
    cpu = jax.sharding.SingleDeviceSharding(jax.devices("cpu")[0])
    on_cpu = lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=cpu)
    try:
        return compile_(jax.tree.map(on_cpu, args))
    except Exception as e:  # e.g. constants committed to the GPU: compile there instead
        print(f"warning: update compiled on {jax.default_backend()} ({e})"[:300])
        return compile_(args)


def one_agent_update(cfg: C.Config):
    """compiled_update of one agent (seed 0, one device) of cfg, from abstract shapes."""
    cfg = dataclasses.replace(cfg, seeds=(0,), progress=False, devices=1)
    env = envs.from_config(cfg.env)
    program = make_program(cfg, env)
    keys, pools = training_pools(cfg, env)
    return compiled_update(program, jax.eval_shape(program.init, keys, pools), cfg)


def cost_flops(compiled) -> float | None:
    """XLA's cost-analysis FLOP count of a compiled update."""
    # Counted on the CPU backend, whose cost analysis counts a scan body once (not per
    # step): an undercount (docs/benchmarks.md, FLOP counts; module_flops multiplies
    # bodies by their trip counts). The GPU backend's analysis undercounts further
    # (87.6 GFLOP for the paper update).
    cost = compiled.cost_analysis()
    if isinstance(cost, list):
        cost = cost[0]
    return float(cost.get("flops", 0.0)) if cost else None


def measure(
    base: C.Config,
    agents: int,
    chunks: int,
    devices: int,
    count_flops: bool = True,
    barrier: str = "",
    trace: str = "",
) -> dict:
    cfg = dataclasses.replace(
        base, seeds=tuple(range(agents)), progress=False, devices=devices
    )
    env = envs.from_config(cfg.env)
    program = make_program(cfg, env)
    keys, pools = training_pools(cfg, env)
    t0 = time.time()
    runner = jax.block_until_ready(program.prefill(program.init(keys, pools))[0])
    prefill_s = time.time() - t0
    print(f"[{agents} agents] init + prefill {prefill_s:.1f} s", flush=True)
    t0 = time.time()
    runner, m = program.train_chunk(runner)
    jax.block_until_ready(m)
    compile_s = time.time() - t0
    print(f"[{agents} agents] first chunk (compile) {compile_s:.1f} s", flush=True)
    if barrier:  # bench/share.py: every process times its chunks at the same time
        wait_for_peers(barrier)
    t0 = time.time()
    for _ in range(chunks):
        runner, m = program.train_chunk(runner)
    jax.block_until_ready(m)
    dt = (time.time() - t0) / chunks
    if trace:  # one more chunk under the profiler, for bench/xla_profile.py
        with jax.profiler.trace(os.path.join(trace, f"agents-{agents}")):
            runner, m = program.train_chunk(runner)
            jax.block_until_ready(m)
    iters = iters_per_chunk(cfg)
    q, p = cfg.block
    updates = iters // q * p
    flops = trips = None
    if count_flops and agents == 1:
        compiled = compiled_update(program, runner, cfg)
        text = compiled.as_text()
        # A GPU compile (the fallback) runs its products as library calls, not dots.
        trips = None if "__cublas" in text else module_flops(text)
        flops = cost_flops(compiled)
    stats = jax.devices()[0].memory_stats() or {}  # None on a CPU
    assert np.isfinite(np.asarray(m["wm/loss"])).all()
    return {
        "agents": agents,
        "devices": program.devices,
        "chunk_seconds": dt,
        "updates_per_chunk": updates,
        "first_chunk_seconds": compile_s,
        "init_prefill_seconds": prefill_s,
        "updates_per_s_per_agent": updates / dt,
        "updates_per_s_total": updates * agents / dt,
        "env_steps_per_s_total": iters * cfg.env.num_envs * agents / dt,
        "update_flops": flops,
        # Dots and convolutions with every loop body times its trip count (bench/flops.py).
        "update_flops_trips": trips,
        # Peak device memory of the process so far (programs of fewer agents ran first).
        "peak_memory_gib": stats.get("peak_bytes_in_use", 0) / 2**30 or None,
    }


@dataclasses.dataclass(frozen=True)
class Options:
    agents: str = opt("1,10,40", "agent counts G to time, comma-separated")
    chunks: int = opt(2, "timed train chunks (after one compiling chunk)")
    devices: str = opt("0", "device counts to compare, e.g. 1,2 (0 = all)")
    out: str = opt(os.path.join(os.path.dirname(__file__), "results"), "JSON folder")
    suffix: str = opt("", "appended to the JSON file name")
    flops: bool = opt(
        True, "count one update's FLOPs (a CPU compile of it; --no-flops skips)"
    )
    barrier: str = opt(
        "", "PEERS:DIR: after compiling, wait until PEERS processes are ready in DIR"
    )
    trace: str = opt(
        "", "folder: trace one more chunk per row (read by bench/xla_profile.py)"
    )


def main() -> None:
    got = parse_options(Options, None, __doc__, rest=True)
    args, overrides = got.options, got.rest
    with refusing_bad_input():
        base = C.parse(defaults_then(["train.chunk_iters=8"], overrides))
    dev = jax.devices()[0]
    kind = dev.device_kind
    peak = next((v for k, v in PEAK_TFLOPS.items() if k in kind), None)
    rows = []
    for d in args.devices.split(","):
        for g in args.agents.split(","):
            rows.append(
                measure(
                    base,
                    int(g),
                    args.chunks,
                    int(d),
                    args.flops,
                    args.barrier,
                    args.trace,
                )
            )
            # Written after every row: a run cut short keeps the rows it finished.
            path = write_result(
                args.out,
                f"train{args.suffix}",
                dev,
                {"config": C.to_dict(base), "rows": with_ratios(rows, peak)},
            )
    print(f"device: {kind}  config: {' '.join(overrides) or 'paper'}")
    print(
        f"{'agents':>6} {'dev':>4} {'upd/s/agent':>12} {'upd/s total':>12} {'env st/s':>10} "
        f"{'chunk s':>8} {'wall x vs 1':>11}"
    )
    for r in rows:
        print(
            f"{r['agents']:>6} {r['devices']:>4} {r['updates_per_s_per_agent']:>12.2f} "
            f"{r['updates_per_s_total']:>12.2f} {r['env_steps_per_s_total']:>10.1f} "
            f"{r['chunk_seconds']:>8.2f} {r['wall_ratio_vs_1']:>11.2f}"
        )
    one = rows[0]
    if one["update_flops_trips"]:
        f = one["update_flops_trips"]
        achieved = f * one["updates_per_s_per_agent"]
        print(
            f"one update: {f / 1e9:.1f} GFLOP with the scans' trip counts "
            f"({one['update_flops'] / 1e9:.1f} by XLA's cost analysis); "
            f"1 agent reaches {achieved / 1e12:.3f} TFLOP/s"
        )
    print("wrote", path)


if __name__ == "__main__":
    main()
