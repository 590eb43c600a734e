"""Spread the agent axis over devices: each device runs the vmapped program on G/D agents.

Agents never talk to each other, so the program is `shard_map` of the agent-vmapped
function over a 1-D mesh named ``agents``: no collectives, and each agent computes the
same thing whatever the device count (up to float reassociation inside XLA fusions).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

import jax
from jax.sharding import Mesh, NamedSharding, PartitionSpec

AXIS = "agents"
HOST_FLAG = "--xla_force_host_platform_device_count"


def use_host_devices(count: int | None = None) -> None:
    """Before jax's first device query: expose `count` (default: all cores) CPU devices.

    On a CPU the agent axis can then be split over the cores (one XLA device each);
    GPU runs are unaffected. A flag the user already set in XLA_FLAGS wins.
    """
    flags = os.environ.get("XLA_FLAGS", "")
    if HOST_FLAG in flags:
        return
    count = count or os.cpu_count() or 1
    os.environ["XLA_FLAGS"] = f"{flags} {HOST_FLAG}={count}".strip()


def agent_mesh(num_agents: int, max_devices: int = 0) -> Mesh | None:
    """1-D mesh over the most devices (<= max_devices, 0 = all) that divide num_agents."""
    devices = jax.devices()
    limit = min(len(devices), max_devices or len(devices), num_agents)
    d = max(k for k in range(1, limit + 1) if num_agents % k == 0)
    return Mesh(devices[:d], (AXIS,)) if d > 1 else None


def over_agents(
    fn: Callable, mesh: Mesh | None, donate: bool = False
) -> Callable[..., Any]:
    """jit(vmap(fn)) with every argument and output split along its leading agent axis."""
    donate_argnums = (0,) if donate else ()
    vfn = jax.vmap(fn)
    if mesh is None:
        return jax.jit(vfn, donate_argnums=donate_argnums)
    spec = PartitionSpec(AXIS)
    jitted = jax.jit(
        jax.shard_map(vfn, mesh=mesh, in_specs=spec, out_specs=spec, check_vma=False),
        donate_argnums=donate_argnums,
    )
    sharding = NamedSharding(mesh, spec)

    def call(*args):
        # Host arrays and checkpoints loaded on one device are placed once here;
        # arrays already split this way are not copied.
        return jitted(*jax.device_put(args, sharding))

    call.lower = lambda *a: jitted.lower(*jax.device_put(a, sharding))
    return call
