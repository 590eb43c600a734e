"""Checkpoints: a pytree's arrays and metadata in one atomic, sha256-checked flax msgpack.

Format 2 keys every array by its path in the tree (``jax.tree_util.keystr``: e.g.
``.agent.wm['rssm']['gru']['kernel']``) and lists the paths in the tree's flatten order,
so a tree whose order changes still loads each array into its own place, and a renamed
or missing leaf is refused by name. Format 1 (arrays keyed by flatten index, no format
number) is read through ``_from_format_1``; a newer format is refused with one line.

jax, flax and the replay module are imported inside the functions that need them, so the
entry scripts can check a run directory with this module before jax starts (seconds).
"""

from __future__ import annotations

import json
import os
from typing import Any, NamedTuple

from mjx_dreamer.run.files import CheckpointError, _read, unverified, write_checked

CHECKPOINT = "checkpoint.msgpack"
AGENT_FILE = "agent.msgpack"  # the parameters alone: what evaluation and dreams read
FORMAT = 2  # path-keyed arrays (format 1: keyed by flatten index)


def acting_file(run_dir: str) -> str:
    """The file evaluation and dreams read: the agent file, else (older runs) the checkpoint."""
    agent = os.path.join(run_dir, AGENT_FILE)
    return agent if os.path.isfile(agent) else os.path.join(run_dir, CHECKPOINT)


class Stored(NamedTuple):
    """A checkpoint read from disk and verified, not yet fitted to a template."""

    path: str
    meta: dict
    leaves: dict  # {tree path: np.ndarray} (format 1: {"0": ..., "1": ...})
    format: int


def read_checkpoint(run_dir: str, name: str = CHECKPOINT) -> Stored:
    """Read and verify a run's checkpoint file `name` (before building anything)."""
    from flax import serialization

    path = os.path.join(run_dir, name)
    payload, verified = _read(path, "checkpoint")
    try:
        tree = serialization.msgpack_restore(payload)
        meta, leaves = json.loads(tree["meta"]), tree["leaves"]
        version = int(tree.get("format", 1))
    except Exception as e:  # msgpack raises many types on truncated data
        raise CheckpointError(
            f"corrupt checkpoint {path}: {type(e).__name__}"
        ) from None
    if version > FORMAT:
        raise CheckpointError(
            f"checkpoint {path} has format {version}; this version reads formats 1 to "
            f"{FORMAT} (a newer mjx-dreamer wrote it)"
        )
    if not verified:  # only a file that decodes is worth the warning
        unverified(path, "checkpoint")
    return Stored(path, meta, leaves, version)


def read_meta(path: str) -> dict:
    """A checkpoint file's metadata ({"chunk", "env_steps", ...}) without reading its
    arrays: the payload's map is streamed up to its "meta" entry (no jax)."""
    import msgpack

    from mjx_dreamer.run.files import HEADER, MAGIC

    with open(path, "rb") as f:
        if f.read(len(MAGIC)) == MAGIC:
            f.seek(HEADER)
        else:
            f.seek(0)
        try:
            unpacker = msgpack.Unpacker(f, raw=False, max_buffer_size=1 << 31)
            for _ in range(unpacker.read_map_header()):
                if unpacker.unpack() == "meta":
                    return json.loads(unpacker.unpack())
                unpacker.skip()
        except Exception as e:  # msgpack raises many types on damaged data
            raise CheckpointError(
                f"corrupt checkpoint {path}: {type(e).__name__}"
            ) from None
    raise CheckpointError(f"corrupt checkpoint {path}: no metadata")


def save_checkpoint(run_dir: str, tree: Any, meta: dict, name: str = CHECKPOINT) -> str:
    """Save a pytree (e.g. the batched Runner) and its metadata atomically as `name`, checksummed.

    Every process must call it (the agent shards are gathered); process 0 writes.
    """
    import jax
    from flax import serialization

    from mjx_dreamer.loop import sharding

    flat, _ = jax.tree_util.tree_flatten_with_path(sharding.to_host(tree))
    path = os.path.join(run_dir, name)
    if sharding.is_main():
        keys = [jax.tree_util.keystr(p) for p, _ in flat]
        payload = {
            "format": FORMAT,
            "meta": json.dumps(meta),
            "order": keys,
            "leaves": dict(zip(keys, (x for _, x in flat), strict=True)),
        }
        write_checked(path, serialization.msgpack_serialize(payload))
    return path


def load_checkpoint(
    run_dir: str, template: Any, stored: Stored | None = None, name: str = CHECKPOINT
) -> tuple[Any, dict]:
    """Restore a pytree shaped like `template` (arrays or ShapeDtypeStructs) and its meta.

    `template` may be a function of the stored meta that returns the template;
    `stored` is a read_checkpoint result (default: read it now).
    """
    import jax

    path, meta, leaves_in, version = stored or read_checkpoint(run_dir, name)
    if callable(template):
        template = template(meta)
    flat, treedef = jax.tree_util.tree_flatten_with_path(template)
    keys = [jax.tree_util.keystr(p) for p, _ in flat]
    if version == 1:
        leaves_in = _from_format_1(path, leaves_in, keys)
    missing = [k for k in keys if k not in leaves_in]
    extra = [k for k in leaves_in if k not in set(keys)]
    if missing or extra:
        what = (
            f"lacks {missing[0]}" if missing else f"has {extra[0]}, which it does not"
        )
        raise CheckpointError(
            f"checkpoint {path} does not match the config: it {what} "
            f"({len(leaves_in)} arrays stored, {len(keys)} expected)"
        )
    leaves = []
    for key, (_, spec) in zip(keys, flat, strict=True):
        x = leaves_in[key]
        if x.shape != spec.shape or x.dtype != spec.dtype:
            raise CheckpointError(
                f"checkpoint {path} does not match the config ({key}: "
                f"{(x.shape, x.dtype)} vs {(spec.shape, spec.dtype)})"
            )
        leaves.append(x)
    return jax.tree.unflatten(treedef, leaves), meta


def _from_format_1(path: str, leaves: dict, keys: list[str]) -> dict:
    """Format 1 (arrays keyed by flatten index) -> keyed by the template's paths; the
    template's flatten order is the one the file was written in."""
    if len(leaves) != len(keys) or set(leaves) != {str(i) for i in range(len(keys))}:
        raise CheckpointError(
            f"checkpoint {path} has {len(leaves)} arrays, the config expects {len(keys)}"
        )
    return {k: leaves[str(i)] for i, k in enumerate(keys)}


def save_runner(run_dir: str, runner, meta: dict) -> None:
    """Checkpoint the runner with only the written rows of each replay ring."""
    import jax

    from mjx_dreamer.loop import replay as rb
    from mjx_dreamer.loop import sharding

    host = sharding.to_host(runner)
    replay = rb.trim(host.replay)
    rows = jax.tree.leaves(replay.data)[0].shape[1]
    save_checkpoint(run_dir, host._replace(replay=replay), meta | {"rows": rows})


def load_runner(run_dir: str, template, stored: Stored | None = None):
    """Restore a `save_runner` checkpoint into `template`'s shapes (its ring may be larger)."""
    import jax

    from mjx_dreamer.loop import replay as rb

    ring = template.replay.data
    capacity = jax.tree.leaves(ring)[0].shape[1]

    def fitted(meta: dict):  # older checkpoints hold the whole ring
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

    runner, meta = load_checkpoint(run_dir, fitted, stored)
    return runner._replace(replay=rb.untrim(runner.replay, capacity)), meta
