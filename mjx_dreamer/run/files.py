"""Run-directory files: atomic writes, sha256-checked files, JSON lines (no jax).

The entry scripts check their inputs with this module before jax starts; checkpoints
built on it are in run/checkpoint.py.

Fault points: every write here passes named points (``<file name>:written`` once the
temporary holds the new bytes, ``<file name>:renamed`` once it replaced the old file,
``<file name>:half`` halfway through a JSON line). With ``MJX_DREAMER_FAULT=<point>``
(or ``<point>#<n>``: its n-th pass) the process kills itself there with SIGKILL: the
crash-consistency tests (tests/test_crash.py) stop a run at each write in turn.
"""

from __future__ import annotations

import gzip
import hashlib
import json
import os
import re
import secrets
import signal
import string
import sys
import tempfile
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


_passes: dict[str, int] = {}


def fault(point: str, before=None) -> None:
    """SIGKILL this process at the point MJX_DREAMER_FAULT names (see the module doc),
    after before() (what the write has done when it is cut short)."""
    want = os.environ.get("MJX_DREAMER_FAULT")
    if not want:
        return
    name, _, nth = want.partition("#")
    if name != point:
        return
    _passes[point] = _passes.get(point, 0) + 1
    if _passes[point] == int(nth or 1):
        if before is not None:
            before()
        sys.stdout.flush()
        sys.stderr.flush()
        os.kill(os.getpid(), signal.SIGKILL)


def check_writable(folder: str, what: str = "output folder") -> None:
    """CheckpointError (one line) unless folder is, or can be made, a folder this
    process can write in: a file made and removed in it (or in the nearest folder above
    that exists) shows it; nothing is left behind."""
    path = os.path.abspath(folder)
    if os.path.exists(path) and not os.path.isdir(path):
        raise CheckpointError(f"{what} {folder} is a file, not a folder")
    probe = path
    while not os.path.exists(probe):
        probe = os.path.dirname(probe)
    if not os.path.isdir(probe):
        raise CheckpointError(f"{what} {folder}: {probe} is a file, not a folder")
    try:
        fd, tmp = tempfile.mkstemp(dir=probe, prefix=".write-test-")
        os.close(fd)
        os.unlink(tmp)
    except OSError as e:
        raise CheckpointError(
            f"{what} {folder} cannot be written ({e.strerror or e} in {probe})"
        ) from None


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
        fault(f"{base}:written")
        os.replace(tmp, path)
        fault(f"{base}:renamed")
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
    stored = _stored_digest(bytes(blob[:HEADER]), path, what)
    if stored is None:
        return blob, False
    _compare(path, what, stored, hashlib.sha256(blob[HEADER:]).hexdigest())
    return blob[HEADER:], True


def verify_checked(path: str, what: str = "checkpoint") -> None:
    """read_checked's checks without holding the file (no warning for one without)."""
    if not os.path.isfile(path):
        raise CheckpointError(f"no {what} at {path}")
    with open(path, "rb") as f:
        stored = _stored_digest(f.read(HEADER), path, what)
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


# A file without the header is a bare flax msgpack payload: it starts with a map.
_MSGPACK_MAP = {*range(0x80, 0x90), 0xDE, 0xDF}


def _stored_digest(header: bytes, path: str, what: str) -> str | None:
    """The hex digest of a write_checked header; None for a file without one (a bare
    msgpack map); CheckpointError for a header that is neither."""
    if header[: len(MAGIC)] != MAGIC:
        if header[:1] and header[0] in _MSGPACK_MAP:
            return None
        raise CheckpointError(
            f"corrupt {what} {path}: it starts with neither the checksum header nor a "
            "checkpoint; the file was damaged or is not a checkpoint"
        )
    if header[-1:] != b"\n":
        return ""  # a damaged header never matches
    return header[len(MAGIC) : -1].decode("ascii", "replace")


def _hex(text: str) -> str:
    """A stored digest as printable text: characters that are not hex show as '?'."""
    return "".join(c if c in string.hexdigits else "?" for c in text) or "?"


def _compare(path: str, what: str, stored: str, actual: str) -> None:
    if stored != actual:
        raise CheckpointError(
            f"corrupt {what} {path}: its sha256 does not match the one stored with it "
            f"({actual[:12]}... vs {_hex(stored[:12])}...); the file was damaged after "
            "it was written"
        )


class JsonlWriter:
    """Append-only JSON-lines log, each line one write; resume cuts it back to a
    checkpoint (resume_to)."""

    def __init__(self, path: str, enabled: bool = True):
        self.path, self.enabled = path, enabled  # disabled: processes other than 0

    def write(self, record: dict) -> None:
        if not self.enabled:
            return
        line = (json.dumps(record, sort_keys=True) + "\n").encode()
        base = os.path.basename(self.path)
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)
        try:
            fault(f"{base}:half", lambda: os.write(fd, line[: len(line) // 2]))
            done = 0
            while done < len(line):  # one write, unless the kernel takes part of it
                done += os.write(fd, line[done:])
        finally:
            os.close(fd)

    def resume_to(self, key: str, value: float) -> list[str]:
        """Cut the log back to record[key] <= value (resume: forget unsaved progress),
        mending a torn last line (a write cut short) -> what was done, one line each.

        A damaged line before the last is refused (CheckpointError): it was not torn
        by an interrupted append, and the log's earlier rows would be lost."""
        if not self.enabled or not os.path.exists(self.path):
            return []
        with open(self.path, "rb") as f:
            lines = f.read().split(b"\n")
        notes, rows = [], []
        tail = lines.pop()  # after the last newline: b"" when the file is whole
        if tail.strip():
            notes.append(
                f"{self.path}: dropped a torn last line ({len(tail)} bytes) that an "
                "interrupted write left"
            )
        for n, raw in enumerate(lines, 1):
            if not raw.strip():
                continue
            try:
                rows.append(json.loads(raw))
            except json.JSONDecodeError:
                if n == len(lines):
                    notes.append(
                        f"{self.path}: dropped a torn last line ({len(raw)} bytes) "
                        "that an interrupted write left"
                    )
                    continue
                raise CheckpointError(
                    f"{self.path}: line {n} is damaged (not JSON); it was not left by an "
                    "interrupted write: restore the file or remove the line"
                ) from None
        keep = [r for r in rows if r.get(key, 0) <= value]
        if len(keep) < len(rows):
            notes.append(
                f"{self.path}: dropped {len(rows) - len(keep)} rows past the checkpoint "
                f"at {key} {value}"
            )
        if notes:
            atomic_write(
                self.path,
                "".join(json.dumps(r, sort_keys=True) + "\n" for r in keep).encode(),
            )
        return notes


def read_jsonl(path: str) -> list[dict]:
    """Rows of a .jsonl file, or of a .jsonl.gz one (results/ keeps them gzipped)."""
    with (gzip.open if path.endswith(".gz") else open)(path, "rt") as f:
        return [json.loads(line) for line in f if line.strip()]
