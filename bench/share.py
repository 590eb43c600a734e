"""Independent programs sharing one device: k training processes at once against one alone.

    python -m bench.share --procs 1,2,3 --agents 30 [key=value ...]   # config overrides as train.py
    python -m bench.share --procs 1,2 --pin --agents 5 model=cpu ...   # a CPU: a core set each

Each process is `python -m bench.train --agents A --chunks C --no-flops` with its own output
folder; they compile, wait for each other (bench.train --barrier), then time their chunks
together. `speedup` = k x t(1) / t(k), with t the mean seconds per chunk, is what running k
programs at once gains over running them one after the other: above 1, a block finishes
sooner with its programs side by side. (A process that finishes its timed chunks first stops
sharing the device, so give every process the same work.) With --pin each of the k
processes runs on its own 1/k of the cores this one may use (CPU affinity), so on a CPU it
gets one XLA device per core it holds (loop/cores.py). Prints a table and writes
bench/results/share-<platform>-<date>.json.
"""

from __future__ import annotations

import dataclasses
import glob
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from types import SimpleNamespace

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from bench.common import cpu_seconds, parse_options, write_result  # noqa: E402
from mjx_dreamer.cli.study_together import child_env  # noqa: E402
from mjx_dreamer.config.options import opt  # noqa: E402
from mjx_dreamer.loop.cores import core_shares  # noqa: E402


@dataclasses.dataclass(frozen=True)
class Options:
    procs: str = opt("1,2", "numbers of processes run at once, comma-separated")
    agents: int = opt(30, "vmapped agents per process")
    chunks: int = opt(3, "timed train chunks per process (after one compiling chunk)")
    out: str = opt(os.path.join(os.path.dirname(__file__), "results"), "JSON folder")
    suffix: str = opt("", "appended to the JSON file name")
    pin: bool = opt(False, "pin each of the k processes to its 1/k of the cores")


def summarize(rows: list[dict]) -> list[dict]:
    """Rows {procs, chunk_seconds: [per process]} -> with mean seconds, total updates/s
    and speedup over running the processes one after the other (the procs=1 row's)."""
    for r in rows:
        r["mean_chunk_seconds"] = sum(r["chunk_seconds"]) / len(r["chunk_seconds"])
        r["updates_per_s_total"] = sum(
            r["updates_per_chunk"] * r["agents"] / s for s in r["chunk_seconds"]
        )
    one = next((r for r in rows if r["procs"] == 1), None)
    if one is not None:
        for r in rows:
            speedup = r["procs"] * one["mean_chunk_seconds"] / r["mean_chunk_seconds"]
            r["speedup_vs_sequential"] = speedup
    return rows


def _children_cpu() -> float:
    """CPU seconds of this process's waited-for children so far."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def run_together(k: int, opts: Options, overrides: list[str]):
    """Start k bench.train processes, wait for all -> ({procs, chunk_seconds, ...}, the
    device they ran on)."""
    tmp = tempfile.mkdtemp(prefix="share-")
    load1 = os.getloadavg()[0]  # what else ran: the 1-minute load before they start,
    busy, kids = cpu_seconds(), _children_cpu()  # and other processes' CPU seconds
    env = dict(os.environ, XLA_PYTHON_CLIENT_PREALLOCATE="false")  # k share the memory
    procs = []
    pins = core_shares(k, sorted(os.sched_getaffinity(0))) if opts.pin else [None] * k
    for i in range(k):
        cmd = [sys.executable, "-m", "bench.train", f"--agents={opts.agents}"]
        cmd += [f"--chunks={opts.chunks}", "--no-flops", f"--out={tmp}/p{i}"]
        cmd += [f"--barrier={k}:{tmp}/barrier", *overrides]
        log = open(os.path.join(tmp, f"p{i}.log"), "w")
        pin, child = None, env
        if pins[i]:  # its cores, and one XLA device per core it holds (as study.py's)
            pin = lambda c=pins[i]: os.sched_setaffinity(0, c)
            child = child_env(env, pins[i])
        popen = subprocess.Popen(
            cmd, cwd=ROOT, env=child, stdout=log, stderr=log, preexec_fn=pin
        )
        procs.append((popen, log))
    t0 = time.time()
    for p, log in procs:
        p.wait()
        log.close()
    wall = time.time() - t0
    others = cpu_seconds() - busy - (_children_cpu() - kids)
    records = []
    for i, (p, _) in enumerate(procs):
        files = glob.glob(os.path.join(tmp, f"p{i}", "train-*.json"))
        if p.returncode != 0 or not files:
            tail = open(os.path.join(tmp, f"p{i}.log")).read()[-1500:]
            sys.exit(f"error: process {i} of {k} failed (exit {p.returncode}): {tail}")
        records.append(json.load(open(files[0])))
    first = records[0]["rows"][0]
    device = SimpleNamespace(
        device_kind=records[0]["device"], platform=records[0]["platform"]
    )
    row = {
        "procs": k,
        "agents": opts.agents,
        "updates_per_chunk": first["updates_per_chunk"],
        "chunk_seconds": [r["rows"][0]["chunk_seconds"] for r in records],
        "first_chunk_seconds": [r["rows"][0]["first_chunk_seconds"] for r in records],
        "peak_memory_gib": [r["rows"][0]["peak_memory_gib"] for r in records],
        "wall_seconds": wall,
        "cores": pins,
        "load": {"load1_before": load1, "others_cpu_s": round(others, 2)},
    }
    return row, device


def main() -> None:
    got = parse_options(Options, None, __doc__, rest=True)
    opts, overrides = got.options, got.rest
    counts = [int(k) for k in opts.procs.split(",")]
    if 1 not in counts:
        counts = [1, *counts]  # the speedup is against one process alone
    rows, path = [], ""
    for k in counts:
        row, device = run_together(k, opts, overrides)
        rows.append(row)
        path = write_result(
            opts.out,
            f"share{opts.suffix}",
            device,
            {"overrides": overrides, "rows": summarize(rows)},
        )
        print(f"[{k} processes] done in {rows[-1]['wall_seconds']:.0f} s", flush=True)
    print(
        f"{'procs':>5} {'agents each':>11} {'chunk s':>8} {'upd/s total':>12} {'speedup':>8}"
    )
    for r in rows:
        print(
            f"{r['procs']:>5} {r['agents']:>11} {r['mean_chunk_seconds']:>8.2f} "
            f"{r['updates_per_s_total']:>12.1f} {r['speedup_vs_sequential']:>8.2f}"
        )
    print("wrote", path)


if __name__ == "__main__":
    main()
