"""Which device kernels one training update of G vmapped agents spends its time in.

    python -m bench.trace_update --agents 40 [key=value ...]

Traces a few updates with the JAX profiler, then sums the device-side events of the
trace by kernel name and by a coarse class (matmul, fusion, copy, rng, ...). Prints the
top kernels and writes bench/results/trace-<platform>-<date>.json (the raw trace is too
big to keep and stays in --trace-dir).
"""

from __future__ import annotations

import collections
import dataclasses
import glob
import gzip
import json
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# `python bench/<script>.py`: the repository first (bench/envs.py is not envs).
sys.path.insert(0, ROOT)

from mjx_dreamer.loop.sharding import use_host_devices  # noqa: E402

use_host_devices()
import jax  # noqa: E402

from bench.common import parse_options, refusing_bad_input, write_result  # noqa: E402
from bench.profile_update import prefilled  # noqa: E402
from mjx_dreamer import config as C  # noqa: E402
from mjx_dreamer.config.options import opt  # noqa: E402
from mjx_dreamer.loop.sharding import over_agents  # noqa: E402

CLASSES = (  # first match wins; names as XLA / cuBLAS / cuDNN print them
    ("matmul", ("gemm", "cublas", "cutlass", "sm90_xmma", "dot", "matmul", "wgmma")),
    ("rng", ("rng", "threefry", "philox", "random")),
    ("reduce", ("reduce", "scatter", "sort")),
    ("copy", ("copy", "memcpy", "memset", "transpose", "dynamic-update", "concat")),
    ("fusion", ("fusion", "loop_", "input_", "triton")),
)


def kernel_class(name: str) -> str:
    low = name.lower()
    for cls, keys in CLASSES:
        if any(k in low for k in keys):
            return cls
    return "other"


def _names(trace: dict, kind: str) -> dict:
    """Metadata names: process_name by pid or thread_name by (pid, tid)."""
    key = (
        (lambda e: e["pid"]) if kind == "process" else (lambda e: (e["pid"], e["tid"]))
    )
    return {
        key(e): e.get("args", {}).get("name", "")
        for e in trace["traceEvents"]
        if e.get("ph") == "M" and e.get("name") == f"{kind}_name"
    }


def device_events(trace: dict) -> tuple[list[dict], dict]:
    """Kernel events of the GPU streams (else all events) and us per device thread."""
    procs, threads = _names(trace, "process"), _names(trace, "thread")
    dev = {p for p, n in procs.items() if "/device:" in n and "CPU" not in n}
    evs = [e for e in trace["traceEvents"] if e.get("ph") == "X" and "dur" in e]
    if not dev:
        return evs, {}
    evs = [e for e in evs if e["pid"] in dev]
    per_thread: collections.Counter = collections.Counter()
    for e in evs:
        per_thread[threads.get((e["pid"], e["tid"]), str(e["tid"]))] += e["dur"]
    # A GPU's rows overlap: "XLA Modules" spans whole programs, "XLA Ops" the HLO ops,
    # and the "Stream #..." rows the kernels that ran; only the kernels are summed.
    streams = [
        e for e in evs if threads.get((e["pid"], e["tid"]), "").startswith("Stream")
    ]
    return (streams or evs), dict(per_thread)


def summarize(trace: dict, updates: int, top: int) -> dict:
    """Per-update microseconds by kernel name and by class, biggest first."""
    events, per_thread = device_events(trace)
    by_name: collections.Counter = collections.Counter()
    count: collections.Counter = collections.Counter()
    for e in events:
        by_name[e["name"]] += e["dur"] / updates
        count[e["name"]] += 1
    by_class: collections.Counter = collections.Counter()
    for n, us in by_name.items():
        by_class[kernel_class(n)] += us
    total = sum(by_name.values())
    return {
        "device_us_per_update": total,
        "kernels_per_update": sum(count.values()) / updates,
        "by_class_us": dict(by_class.most_common()),
        "by_thread_us": {k: v / updates for k, v in per_thread.items()},
        "top_kernels": [
            {"name": n[:160], "us": us, "calls": count[n] / updates}
            for n, us in by_name.most_common(top)
        ],
    }


@dataclasses.dataclass(frozen=True)
class Options:
    agents: int = opt(40, "vmapped agents G")
    updates: int = opt(3, "updates traced")
    top: int = opt(40, "kernels listed")
    trace_dir: str = opt("/tmp/mjx-trace", "folder of the raw trace")
    out: str = opt(os.path.join(os.path.dirname(__file__), "results"), "JSON folder")
    suffix: str = opt("", "appended to the JSON file name")


def main() -> None:
    got = parse_options(Options, None, __doc__, rest=True)
    args = got.options
    with refusing_bad_input():
        base = C.parse(got.rest)
    cfg, program, runner, _, batch, ks = prefilled(base, args.agents)
    agent = program.agent
    update = jax.jit(
        over_agents(lambda s, b, k: agent.update(s, b, k)[0], program.mesh)
    )
    state = jax.block_until_ready(update(runner.agent, batch, ks))  # compile
    t0 = time.time()
    with jax.profiler.trace(args.trace_dir, create_perfetto_trace=True):
        for _ in range(args.updates):
            state = update(state, batch, ks)
        jax.block_until_ready(state)
    wall_ms = 1e3 * (time.time() - t0) / args.updates
    # <host>.trace.json.gz or perfetto_trace.json.gz, the same Chrome trace format;
    # run folders are named by time, so the last path is this run's.
    path = sorted(glob.glob(f"{args.trace_dir}/**/*trace.json.gz", recursive=True))
    with gzip.open(path[-1]) as f:
        summary = summarize(json.load(f), args.updates, args.top)
    print(
        f"{args.agents} agents: {wall_ms:.1f} ms per update traced (wall), "
        f"{summary['device_us_per_update'] / 1e3:.1f} ms of device events, "
        f"{summary['kernels_per_update']:.0f} kernels"
    )
    for th, us in summary["by_thread_us"].items():
        print(f"  row {th[:60]}: {us / 1e3:.2f} ms")
    for cls, us in summary["by_class_us"].items():
        print(f"  {cls:>8} {us / 1e3:8.2f} ms")
    for k in summary["top_kernels"][:20]:
        print(f"  {k['us'] / 1e3:8.2f} ms  x{k['calls']:<5.0f} {k['name'][:100]}")
    out = write_result(
        args.out,
        f"trace{args.suffix}",
        jax.devices()[0],
        {
            "config": C.to_dict(cfg),
            "agents": args.agents,
            "wall_ms": wall_ms,
            **summary,
        },
    )
    print("wrote", out)


if __name__ == "__main__":
    main()
