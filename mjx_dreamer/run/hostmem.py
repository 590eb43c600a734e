"""Host memory for XLA's CPU buffers: a caching allocator (docs/benchmarks.md, section 9).

XLA's CPU runtime allocates an update's buffers (gigabytes at the paper's sizes) afresh at
every call. glibc serves blocks over 32 MiB with new mmap regions and unmaps them on free,
so every call faults in and zeroes all of their pages again (about 0.9M faults and 1-2 s
of system CPU time per `model=small` update on 2 cores). mimalloc (the `cmeel-mimalloc`
dependency) keeps freed blocks of any size for reuse: no faults and no zeroing after the
first call. Without it, glibc's `glibc.malloc.hugetlb=1` tunable (glibc >= 2.35) at least
puts those regions in transparent 2 MiB pages (512x fewer faults, the zeroing remains).

Both must be in place at process start, so the entry points re-exec themselves once
(same interpreter, command line and PID). `MJX_DREAMER_MALLOC=glibc` keeps glibc (with
the huge-page tunable unless GLIBC_TUNABLES names it: `glibc.malloc.hugetlb=0` turns it
off); `MJX_DREAMER_MALLOC=system` changes nothing. A GPU install (a JAX CUDA plugin) gets
the glibc path: its device buffers do not live in host malloc.
"""

from __future__ import annotations

import importlib.metadata
import os
import sys

CHOICE = "MJX_DREAMER_MALLOC"  # auto (default) | mimalloc | glibc | system
TUNABLE = "glibc.malloc.hugetlb"
THP = "/sys/kernel/mm/transparent_hugepage/enabled"
# Keep freed memory (never purge it back to the OS) and serve blocks of any size from
# mimalloc's arenas (larger ones would go to mmap / munmap like glibc's).
MIMALLOC_OPTIONS = {
    "MIMALLOC_PURGE_DELAY": "-1",
    "MIMALLOC_ARENA_MAX_OBJECT_SIZE": "64GiB",
}
CUDA_PLUGINS = ("jax-cuda12-plugin", "jax-cuda13-plugin")


def glibc_version() -> tuple[int, int] | None:
    """(major, minor) of the running glibc, or None (another libc, or not Linux)."""
    try:
        name, version = os.confstr("CS_GNU_LIBC_VERSION").split()
        major, minor = version.split(".")[:2]
        return (int(major), int(minor)) if name == "glibc" else None
    except (AttributeError, OSError, ValueError):
        return None


def thp_mode() -> str:
    """The kernel's transparent-huge-page mode line ('' where there is none)."""
    try:
        with open(THP) as f:
            return f.read()
    except OSError:
        return ""


def mimalloc_library() -> str | None:
    """Path of the installed libmimalloc.so (cmeel-mimalloc), or None."""
    try:
        files = importlib.metadata.files("cmeel-mimalloc") or []
    except importlib.metadata.PackageNotFoundError:
        return None
    for f in files:
        if f.name == "libmimalloc.so":
            path = str(f.locate())
            return path if os.path.exists(path) else None
    return None


def gpu_install() -> bool:
    """Whether a JAX CUDA plugin is installed."""
    for name in CUDA_PLUGINS:
        try:
            importlib.metadata.version(name)
            return True
        except importlib.metadata.PackageNotFoundError:
            pass
    return False


def huge_page_env(
    environ: dict[str, str], glibc: tuple[int, int] | None, thp_mode: str
) -> dict[str, str] | None:
    """The environment with glibc's huge-page tunable, or None where nothing is to change.

    None when the user already chose (GLIBC_TUNABLES names the tunable: `=0` opts out),
    glibc is older than 2.35 or absent, or the kernel's THP mode is `[never]`.
    """
    tunables = environ.get("GLIBC_TUNABLES", "")
    if TUNABLE in tunables or glibc is None or glibc < (2, 35):
        return None
    if not thp_mode or "[never]" in thp_mode:
        return None
    setting = f"{TUNABLE}=1"
    return {
        **environ,
        "GLIBC_TUNABLES": f"{tunables}:{setting}" if tunables else setting,
    }


def malloc_env(
    environ: dict[str, str],
    mimalloc: str | None,
    glibc: tuple[int, int] | None,
    thp_mode: str,
) -> dict[str, str] | None:
    """The environment to re-exec with (mimalloc preloaded, else huge pages), or None.

    None when nothing is to change: the user's choice (MJX_DREAMER_MALLOC=system), a
    mimalloc already preloaded (this is the re-exec'd process), or neither can apply.
    The user's own LD_PRELOAD entries and MIMALLOC_* settings are kept.
    """
    choice = environ.get(CHOICE, "auto")
    if choice not in ("auto", "mimalloc", "glibc", "system"):
        raise ValueError(
            f"{CHOICE}={choice!r}: expected auto, mimalloc, glibc or system"
        )
    preload = environ.get("LD_PRELOAD", "")
    if choice == "system" or "libmimalloc" in preload:
        return None
    if choice != "glibc" and mimalloc:
        return {
            **MIMALLOC_OPTIONS,
            **environ,
            "LD_PRELOAD": f"{mimalloc}:{preload}" if preload else mimalloc,
        }
    return huge_page_env(environ, glibc, thp_mode)


def use_fast_malloc() -> None:
    """At an entry point, before jax is imported: re-exec once with malloc_env."""
    if not sys.platform.startswith("linux") or not sys.orig_argv:  # embedded: empty
        return
    environ = dict(os.environ)
    try:
        lib = None if gpu_install() else mimalloc_library()
        env = malloc_env(environ, lib, glibc_version(), thp_mode())
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    if env is None:
        return
    sys.stdout.flush()
    sys.stderr.flush()
    # Same interpreter and command line (sys.orig_argv keeps `-m module`); same PID.
    os.execve(sys.executable, [sys.executable, *sys.orig_argv[1:]], env)
