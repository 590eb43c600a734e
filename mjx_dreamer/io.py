"""Run-directory I/O: atomic checkpoints (flax msgpack), config.json, metrics.jsonl."""

from __future__ import annotations

import json
import os
import tempfile
from typing import Any

import jax
from flax import serialization

from mjx_dreamer import replay as rb
from mjx_dreamer import sharding

CHECKPOINT = "checkpoint.msgpack"


def enable_compile_cache() -> None:
    """Persist XLA compilations: walker jits take 5-20 s on a CPU, reruns start fast."""
    cache = os.environ.get(
        "MJX_DREAMER_CACHE", os.path.expanduser("~/.cache/mjx_dreamer_jax")
    )
    jax.config.update("jax_compilation_cache_dir", cache)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


class CheckpointError(RuntimeError):
    """A missing, corrupt or incompatible checkpoint (one-line message)."""


def atomic_write(path: str, data: bytes) -> None:
    """Write bytes so that `path` is either the old file or the complete new one."""
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=folder, prefix="." + os.path.basename(path) + ".")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def save_checkpoint(run_dir: str, tree: Any, meta: dict, name: str = CHECKPOINT) -> str:
    """Save a pytree (e.g. the batched Runner) and its metadata atomically as `name`.

    Every process must call it (the agent shards are gathered); process 0 writes.
    """
    leaves = jax.tree.leaves(sharding.to_host(tree))
    path = os.path.join(run_dir, name)
    if sharding.is_main():
        stored = {str(i): x for i, x in enumerate(leaves)}
        payload = {"meta": json.dumps(meta), "leaves": stored}
        atomic_write(path, serialization.msgpack_serialize(payload))
    return path


def load_checkpoint(
    run_dir: str, template: Any, name: str = CHECKPOINT
) -> tuple[Any, dict]:
    """Restore a pytree shaped like `template` (arrays or ShapeDtypeStructs) and its meta.

    `template` may be a function of the stored meta that returns the template.
    """
    path = os.path.join(run_dir, name)
    if not os.path.isfile(path):
        raise CheckpointError(f"no checkpoint at {path}")
    try:
        with open(path, "rb") as f:
            payload = serialization.msgpack_restore(f.read())
        meta = json.loads(payload["meta"])
        stored = payload["leaves"]
    except Exception as e:  # msgpack raises many types on truncated data
        raise CheckpointError(
            f"corrupt checkpoint {path}: {type(e).__name__}"
        ) from None
    if callable(template):
        template = template(meta)
    specs, treedef = jax.tree.flatten(template)
    if len(stored) != len(specs):
        raise CheckpointError(
            f"checkpoint {path} has {len(stored)} arrays, the config expects {len(specs)}"
        )
    leaves = []
    for i, spec in enumerate(specs):
        x = stored.get(str(i))
        if x is None or x.shape != spec.shape or x.dtype != spec.dtype:
            got = None if x is None else (x.shape, x.dtype)
            raise CheckpointError(
                f"checkpoint {path} does not match the config (array {i}: "
                f"{got} vs {(spec.shape, spec.dtype)})"
            )
        leaves.append(x)
    return jax.tree.unflatten(treedef, leaves), meta


def save_runner(run_dir: str, runner, meta: dict) -> None:
    """Checkpoint the runner with only the written rows of each replay ring."""
    host = sharding.to_host(runner)
    replay = rb.trim(host.replay)
    rows = jax.tree.leaves(replay.data)[0].shape[1]
    save_checkpoint(run_dir, host._replace(replay=replay), meta | {"rows": rows})


def load_runner(run_dir: str, template):
    """Restore a `save_runner` checkpoint into `template`'s shapes (its ring may be larger)."""
    ring = template.replay.data
    capacity = jax.tree.leaves(ring)[0].shape[1]

    def stored(meta: dict):  # older checkpoints hold the whole ring
        rows = meta.get("rows", capacity)
        if rows > capacity:
            raise CheckpointError(
                f"checkpoint in {run_dir} holds {rows} replay rows per env, more than "
                f"this config's ring of {capacity}"
            )
        cut = lambda s: jax.ShapeDtypeStruct((s.shape[0], rows, *s.shape[2:]), s.dtype)
        return template._replace(
            replay=template.replay.replace(data=jax.tree.map(cut, ring))
        )

    runner, meta = load_checkpoint(run_dir, stored)
    return runner._replace(replay=rb.untrim(runner.replay, capacity)), meta


class JsonlWriter:
    """Append-only JSON-lines log that can be truncated back to a checkpoint."""

    def __init__(self, path: str, enabled: bool = True):
        self.path, self.enabled = path, enabled  # disabled: processes other than 0

    def write(self, record: dict) -> None:
        if not self.enabled:
            return
        with open(self.path, "a") as f:
            f.write(json.dumps(record, sort_keys=True) + "\n")

    def truncate_after(self, key: str, value: float) -> None:
        """Drop records with record[key] > value (resume: forget unsaved progress)."""
        if not self.enabled or not os.path.exists(self.path):
            return
        with open(self.path) as f:
            rows = [json.loads(line) for line in f if line.strip()]
        keep = [r for r in rows if r.get(key, 0) <= value]
        atomic_write(
            self.path,
            "".join(json.dumps(r, sort_keys=True) + "\n" for r in keep).encode(),
        )


def read_jsonl(path: str) -> list[dict]:
    with open(path) as f:
        return [json.loads(line) for line in f if line.strip()]
