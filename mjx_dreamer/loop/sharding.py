"""Spread the agent axis over devices: each runs the vmapped program on ceil(G/D) agents.

Agents never talk to each other, so the program is `shard_map` of the agent-vmapped
function over a 1-D mesh named ``agents``: no collectives, and each agent computes the
same thing whatever the device count (up to float reassociation inside XLA fusions).

Several hosts: start one process per host with ``JAX_COORDINATOR_ADDRESS=host:port``,
``JAX_NUM_PROCESSES`` and ``JAX_PROCESS_ID`` set (or only the address on a cluster that
jax auto-detects, e.g. SLURM); the mesh then spans every process's devices, results are
gathered to every host, and only process 0 writes files.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from mjx_dreamer.loop.cores import use_host_devices  # noqa: F401 (callers name it here)

AXIS = "agents"


def init_processes() -> None:
    """Before jax's first device query: join the multi-process job named by the env, if any."""
    if not (
        "JAX_COORDINATOR_ADDRESS" in os.environ or "JAX_NUM_PROCESSES" in os.environ
    ):
        return
    n, i = os.environ.get("JAX_NUM_PROCESSES"), os.environ.get("JAX_PROCESS_ID")
    # CPU processes need a collectives backend for the gathers (GPUs use NCCL).
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(
        num_processes=None if n is None else int(n),
        process_id=None if i is None else int(i),
    )


def setup(count: int | None = None) -> None:
    """CLI start: host devices (use_host_devices), then the multi-process job if any."""
    use_host_devices(count)
    init_processes()


def is_main() -> bool:
    """True in the process that writes files (process 0; the only one without jax.distributed)."""
    return jax.process_index() == 0


def sync(name: str) -> None:
    """Barrier across processes (no-op in a single process)."""
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices(name)


def to_host(tree: Any) -> Any:
    """Device pytree -> numpy pytree of global values (agent shards of every process)."""
    leaves, treedef = jax.tree.flatten(tree)
    split = [i for i, x in enumerate(leaves) if _is_global(x)]
    if split:
        from jax.experimental import multihost_utils

        # One gather for every leaf split over processes; the rest is local already.
        got = multihost_utils.process_allgather([leaves[i] for i in split], tiled=True)
        for i, g in zip(split, got, strict=True):
            leaves[i] = g
    return jax.tree.unflatten(treedef, [np.asarray(x) for x in jax.device_get(leaves)])


def _is_global(x) -> bool:
    return isinstance(x, jax.Array) and not x.is_fully_addressable


def agent_mesh(num_agents: int, max_devices: int = 0) -> Mesh | None:
    """1-D mesh for num_agents agents over at most max_devices devices (0 = all).

    Devices that divide the agents split them evenly. In one process, when more
    devices would give each fewer agents even with the count padded up to a multiple
    (5 agents on 2 devices: 3 each instead of 5 on one), the mesh takes them all and
    over_agents pads the agent axis (docs/benchmarks.md, section 2.1).
    """
    devices = jax.devices()
    limit = min(len(devices), max_devices or len(devices), num_agents)
    d = max(k for k in range(1, limit + 1) if num_agents % k == 0)
    if jax.process_count() > 1 and d != len(devices):
        raise ValueError(
            f"{jax.process_count()} processes with {len(devices)} devices in all: "
            f"the agent count ({num_agents}) must be a multiple of {len(devices)}"
        )
    if jax.process_count() == 1 and -(-num_agents // limit) < num_agents // d:
        d = limit
    return Mesh(devices[:d], (AXIS,)) if d > 1 else None


def over_agents(
    fn: Callable, mesh: Mesh | None, donate: bool = False
) -> Callable[..., Any]:
    """jit(vmap(fn)) with every argument and output split along its leading agent axis.

    An agent count the mesh does not divide is padded inside the program with copies
    of the last agent, whose results are dropped; arguments and results then stay
    whole on every device (replicated), and each agent's results equal the unpadded
    program's to float rounding (tests/test_sharding.py).
    """
    donate_argnums = (0,) if donate else ()
    vfn = jax.vmap(fn)
    if mesh is None:
        return jax.jit(vfn, donate_argnums=donate_argnums)
    spec = PartitionSpec(AXIS)
    split = jax.shard_map(
        vfn, mesh=mesh, in_specs=spec, out_specs=spec, check_vma=False
    )
    jitted = jax.jit(split, donate_argnums=donate_argnums)
    sharding, whole = NamedSharding(mesh, spec), NamedSharding(mesh, PartitionSpec())

    def padded(*args):
        count = jax.tree.leaves(args)[0].shape[0]
        extra = -count % mesh.size
        pad = lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], extra, axis=0)])
        out = split(*jax.tree.map(pad, args))
        return jax.tree.map(lambda x: x[:count], out)

    jitted_padded = jax.jit(padded, donate_argnums=donate_argnums, out_shardings=whole)

    def pick(args):
        if jax.tree.leaves(args)[0].shape[0] % mesh.size:
            return jitted_padded, whole
        return jitted, sharding

    def call(*args):
        # Host arrays and checkpoints loaded on one device are placed once here;
        # arrays already placed this way are not copied.
        program, placed = pick(args)
        return program(*jax.device_put(args, placed))

    def lower(*args):
        program, placed = pick(args)
        return program.lower(*jax.device_put(args, placed))

    call.lower = lower
    return call
