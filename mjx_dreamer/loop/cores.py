"""A process's CPU cores and the XLA host devices it exposes on them (no jax import).

On a CPU the agent axis is split over one XLA device per core (loop/sharding.py); which
cores count is the process's CPU affinity, so a process pinned to some cores (taskset, a
batch job, study.py together=k) gets a device per core it may run on.
"""

from __future__ import annotations

import os

HOST_FLAG = "--xla_force_host_platform_device_count"


def usable_cores() -> int:
    """The cores this process may run on: its CPU affinity (taskset, a batch job's
    allocation), not the machine's core count."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0)) or 1
    return os.cpu_count() or 1


def core_shares(k: int, cores: list[int]) -> list[list[int]]:
    """k processes over the cores -> each one's cores: k equal consecutive shares where
    k divides them, else as even as the count allows (one core each past k >= cores)."""
    n = len(cores)
    if k >= n:
        return [[cores[i % n]] for i in range(k)]
    return [cores[i * n // k : (i + 1) * n // k] for i in range(k)]


def with_host_devices(flags: str, count: int) -> str:
    """XLA_FLAGS `flags` with the host device count set to `count` (replaced if set)."""
    kept = [f for f in flags.split() if not f.startswith(HOST_FLAG)]
    return " ".join([*kept, f"{HOST_FLAG}={count}"])


def use_host_devices(count: int | None = None) -> None:
    """Before jax's first device query: expose `count` (default: usable_cores()) CPU devices.

    On a CPU the agent axis can then be split over the cores (one XLA device each);
    GPU runs are unaffected. A flag the user already set in XLA_FLAGS wins.
    """
    flags = os.environ.get("XLA_FLAGS", "")
    if HOST_FLAG in flags:
        return
    os.environ["XLA_FLAGS"] = with_host_devices(flags, count or usable_cores())
