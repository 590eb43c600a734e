"""Run-directory files: atomic writes, sha256-checked files, JSON lines (no jax).

The entry scripts check their inputs with this module before jax starts; checkpoints
built on it are in run/checkpoint.py.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import secrets
import sys
from collections.abc import Sequence

# write_checked's header: MAGIC, the payload's sha256 in hex, a newline; then the payload.
MAGIC = b"mjx-dreamer-sha256:"
HEADER = len(MAGIC) + 64 + 1
_TMP = ".tmp-"


def enable_compile_cache() -> None:
    """Persist XLA compilations: walker jits take 5-20 s on a CPU, reruns start fast."""
    import jax

    cache = os.environ.get(
        "MJX_DREAMER_CACHE", os.path.expanduser("~/.cache/mjx_dreamer_jax")
    )
    jax.config.update("jax_compilation_cache_dir", cache)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


class CheckpointError(RuntimeError):
    """A missing, corrupt or incompatible checkpoint (one-line message)."""


def temporaries(path: str) -> list[str]:
    """Leftover temporaries of `path` from writers that were killed mid-write."""
    folder, base = os.path.split(os.path.abspath(path))
    # ".<base>.tmp-<hex>" (atomic_write) and ".<base>.<8 chars>" (older mkstemp names).
    pat = re.compile(re.escape("." + base) + r"(\.tmp-[0-9a-f]+|\.[a-z0-9_]{8})$")
    try:
        names = os.listdir(folder)
    except FileNotFoundError:
        return []
    return [os.path.join(folder, n) for n in sorted(names) if pat.fullmatch(n)]


def atomic_write(path: str, data: bytes | Sequence[bytes]) -> None:
    """Write bytes (or chunks) so that `path` is either the old file or the complete new one.

    Stale temporaries of `path` (a writer killed mid-write) are removed first. The file
    gets the mode open() would give it (0666 minus the umask), so others on a shared
    filesystem can read it.
    """
    folder, base = os.path.split(os.path.abspath(path))
    for stale in temporaries(path):
        try:
            os.unlink(stale)
        except FileNotFoundError:
            pass
    tmp = os.path.join(folder, f".{base}{_TMP}{secrets.token_hex(4)}")
    chunks = [data] if isinstance(data, (bytes, bytearray, memoryview)) else data
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, "wb") as f:
            for chunk in chunks:
                f.write(chunk)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_checked(path: str, data: bytes) -> None:
    """atomic_write `data` behind a one-line sha256 header (read it with read_checked)."""
    digest = hashlib.sha256(data).hexdigest().encode()
    atomic_write(path, [MAGIC, digest, b"\n", data])


def read_checked(path: str, what: str = "checkpoint") -> memoryview:
    """The payload of a write_checked file, verified against its sha256.

    Raises CheckpointError naming `what` when the file is missing or its bytes do not
    match the stored sha256. A file without the header (written before checksums
    existed) is returned whole, unverified, after a one-line warning on stderr.
    """
    payload, verified = _read(path, what)
    if not verified:
        unverified(path, "checkpoint")
    return payload


def _read(path: str, what: str) -> tuple[memoryview, bool]:
    """(payload, whether a checksum verified it); raises on a missing or damaged file."""
    if not os.path.isfile(path):
        raise CheckpointError(f"no {what} at {path}")
    with open(path, "rb") as f:
        blob = memoryview(f.read())
    stored = _stored_digest(bytes(blob[:HEADER]))
    if stored is None:
        return blob, False
    _compare(path, what, stored, hashlib.sha256(blob[HEADER:]).hexdigest())
    return blob[HEADER:], True


def verify_checked(path: str, what: str = "checkpoint") -> None:
    """read_checked's checks without holding the file (no warning for one without)."""
    if not os.path.isfile(path):
        raise CheckpointError(f"no {what} at {path}")
    with open(path, "rb") as f:
        stored = _stored_digest(f.read(HEADER))
        if stored is None:
            return
        h = hashlib.sha256()
        while chunk := f.read(1 << 24):
            h.update(chunk)
    _compare(path, what, stored, h.hexdigest())


_warned: set[str] = set()


def unverified(path: str, what: str) -> None:
    """The one-line warning for a file without a checksum (once per file)."""
    if path not in _warned:
        _warned.add(path)
        print(
            f"warning: {what} {path} has no checksum header; loading it unverified",
            file=sys.stderr,
        )


def _stored_digest(header: bytes) -> str | None:
    """The hex digest of a write_checked header; None for a file without one."""
    if header[: len(MAGIC)] != MAGIC:
        return None
    if header[-1:] != b"\n":
        return ""  # a damaged header never matches
    return header[len(MAGIC) : -1].decode("ascii", "replace")


def _compare(path: str, what: str, stored: str, actual: str) -> None:
    if stored != actual:
        raise CheckpointError(
            f"corrupt {what} {path}: its sha256 does not match the one stored with it "
            f"({actual[:12]}... vs {stored[:12] or '?'}...); the file was damaged after "
            "it was written"
        )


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
