"""study.py together=k: train k programs of a block at once, each in its own process.

On a CPU one program cannot always use every core well: its agents split over one XLA
device per core, and an agent count the devices do not divide is padded (5 agents on 2
cores run as 3 + 3, loop/sharding.py). k programs side by side, each pinned to its own
1/k of the cores with one device per core it holds, run without the pad; what that gains
is measured in docs/benchmarks.md 2.1. Each process is ``train.py`` with the program's
arguments, so a program trained this way resumes, logs and checkpoints as any other.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

from mjx_dreamer.loop.cores import core_shares, with_host_devices

# The child pins itself to its cores, then runs train.py's entry point with the program's
# arguments (pinning in the child, not in a preexec_fn: a fork hook in this process,
# which has imported jax and its threads, is what jax warns against).
TRAIN = (
    "import os; os.sched_setaffinity(0, {cores}); "
    "from mjx_dreamer.cli.train import script; script()"
)


def child_env(environ: dict[str, str], cores: list[int]) -> dict[str, str]:
    """The environment of a child on `cores`: one XLA host device per core it holds
    (and, on a GPU, memory allocated as needed, since the children share the card)."""
    flags = with_host_devices(environ.get("XLA_FLAGS", ""), len(cores))
    return dict(environ, XLA_FLAGS=flags, XLA_PYTHON_CLIENT_PREALLOCATE="false")


class Interrupted(ValueError):
    """SIGTERM reached study.py while its programs trained in child processes."""


def _raise_on_sigterm(signum, frame):
    raise Interrupted("stopped by SIGTERM; rerunning the command resumes the block")


def train_together(jobs: list[tuple[str, list[str]]]) -> dict[str, float]:
    """[(program name, train.py argv)] trained at once, job i on core share i of
    len(jobs) -> {name: wall seconds}; ValueError naming the programs that failed."""
    shares = core_shares(len(jobs), sorted(os.sched_getaffinity(0)))
    sys.stdout.flush()
    procs: list[subprocess.Popen] = []
    seconds: dict[str, float] = {}
    old = signal.signal(signal.SIGTERM, _raise_on_sigterm)
    t0 = time.time()
    try:
        for (name, argv), cores in zip(jobs, shares, strict=True):
            print(f"[study] {name}: on cores {','.join(map(str, cores))}", flush=True)
            procs.append(
                subprocess.Popen(
                    [sys.executable, "-c", TRAIN.format(cores=set(cores)), *argv],
                    env=child_env(dict(os.environ), cores),
                )
            )
        while len(seconds) < len(jobs):
            for (name, _), p in zip(jobs, procs, strict=True):
                if name not in seconds and p.poll() is not None:
                    seconds[name] = time.time() - t0
            time.sleep(0.5)
    finally:  # interrupted (SIGTERM, Ctrl-C): the children checkpoint and stop too
        signal.signal(signal.SIGTERM, old)
        for p in procs:
            if p.poll() is None:
                p.terminate()
        for p in procs:
            p.wait()
    failed = [
        f"{n} (exit {p.returncode})"
        for (n, _), p in zip(jobs, procs, strict=True)
        if p.returncode
    ]
    if failed:
        raise ValueError(
            f"training failed: {', '.join(failed)} (its error is above); rerunning the "
            "command resumes it"
        )
    return seconds
