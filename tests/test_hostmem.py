"""Host malloc for XLA's CPU buffers: when the entry points re-exec, and that it takes."""

import os
import subprocess
import sys

import pytest

from mjx_dreamer.run import hostmem

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MADVISE = "always [madvise] never\n"
LIB = "/x/libmimalloc.so"


def test_env_adds_the_tunable_and_keeps_the_users_others():
    env = hostmem.huge_page_env({"A": "1"}, (2, 36), MADVISE)
    assert env == {"A": "1", "GLIBC_TUNABLES": "glibc.malloc.hugetlb=1"}
    other = {"GLIBC_TUNABLES": "glibc.malloc.arena_max=2"}
    env = hostmem.huge_page_env(other, (2, 36), MADVISE)
    assert env["GLIBC_TUNABLES"] == "glibc.malloc.arena_max=2:glibc.malloc.hugetlb=1"


@pytest.mark.parametrize(
    "environ, glibc, thp",
    [
        ({"GLIBC_TUNABLES": "glibc.malloc.hugetlb=0"}, (2, 36), MADVISE),  # opted out
        ({"GLIBC_TUNABLES": "glibc.malloc.hugetlb=1"}, (2, 36), MADVISE),  # no loop
        ({}, (2, 34), MADVISE),  # glibc without the tunable
        ({}, None, MADVISE),  # another libc
        ({}, (2, 36), "always madvise [never]\n"),  # THP off in the kernel
    ],
)
def test_no_huge_pages_where_they_cannot_help_or_were_chosen(environ, glibc, thp):
    assert hostmem.huge_page_env(environ, glibc, thp) is None


def test_mimalloc_is_preloaded_first_keeping_the_users_settings():
    env = hostmem.malloc_env({"A": "1"}, LIB, (2, 36), MADVISE)
    assert env["LD_PRELOAD"] == LIB and env["A"] == "1"
    assert env["MIMALLOC_PURGE_DELAY"] == "-1"  # freed blocks are kept for reuse
    mine = {"LD_PRELOAD": "/y/libother.so", "MIMALLOC_PURGE_DELAY": "10"}
    env = hostmem.malloc_env(mine, LIB, (2, 36), MADVISE)
    assert env["LD_PRELOAD"] == f"{LIB}:/y/libother.so"
    assert env["MIMALLOC_PURGE_DELAY"] == "10"
    assert "GLIBC_TUNABLES" not in env


@pytest.mark.parametrize(
    "environ, lib, expect",
    [
        ({"LD_PRELOAD": LIB}, LIB, None),  # the re-exec'd process: no loop
        ({"MJX_DREAMER_MALLOC": "system"}, LIB, None),  # the user's choice
        ({"MJX_DREAMER_MALLOC": "glibc"}, LIB, "glibc.malloc.hugetlb=1"),
        ({}, None, "glibc.malloc.hugetlb=1"),  # not installed: huge pages instead
    ],
)
def test_malloc_choice(environ, lib, expect):
    env = hostmem.malloc_env(environ, lib, (2, 36), MADVISE)
    if expect is None:
        assert env is None
    else:
        assert env["GLIBC_TUNABLES"] == expect and "LD_PRELOAD" not in env


def test_unknown_choice_is_an_error():
    with pytest.raises(ValueError, match="MJX_DREAMER_MALLOC='tc'"):
        hostmem.malloc_env({"MJX_DREAMER_MALLOC": "tc"}, LIB, (2, 36), MADVISE)


# A child that calls use_fast_malloc, then, through libc itself (numpy has its own
# huge-page hints), touches 256 MiB of fresh malloc memory, frees it and touches a second
# 256 MiB block; it reports its LD_PRELOAD / tunables and the page faults of each touch.
CHILD = """
import ctypes, os, resource, sys
sys.path.insert(0, {root!r})
from mjx_dreamer.run.hostmem import use_fast_malloc
use_fast_malloc()
libc = ctypes.CDLL(None)
libc.malloc.restype = ctypes.c_void_p
libc.free.argtypes = [ctypes.c_void_p]
def touch():
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    buf = libc.malloc(1 << 28)
    ctypes.memset(buf, 1, 1 << 28)
    assert ctypes.string_at(buf + 12345, 1)[0] == 1
    libc.free(buf)
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before
first, second = touch(), touch()
print(os.environ.get("LD_PRELOAD", "-"), os.environ.get("GLIBC_TUNABLES", "-"), first, second)
"""


def _child(choice: str | None) -> list[str]:
    drop = ("GLIBC_TUNABLES", "LD_PRELOAD", hostmem.CHOICE)
    env = {k: v for k, v in os.environ.items() if k not in drop}
    if choice:
        env[hostmem.CHOICE] = choice
    cmd = [sys.executable, "-c", CHILD.format(root=ROOT)]
    return subprocess.run(
        cmd, env=env, capture_output=True, text=True, check=True
    ).stdout.split()


def _huge_pages_usable() -> bool:
    glibc, mode = hostmem.glibc_version(), hostmem.thp_mode()
    return hostmem.huge_page_env({}, glibc, mode) is not None


@pytest.mark.skipif(
    hostmem.mimalloc_library() is None or hostmem.gpu_install(),
    reason="needs cmeel-mimalloc (Linux x86_64) and a CPU install",
)
def test_reexec_preloads_mimalloc_which_reuses_freed_blocks():
    preload, _, first, second = _child(None)
    assert "libmimalloc" in preload
    # A fresh block is faulted in once (in 2 MiB pages where THP allows: >= 128 faults),
    # and, freed, is served again without new faults.
    assert int(first) >= 100 and int(second) < 16
    preload, _, first, second = _child("system")
    assert preload == "-"  # the user's choice is kept
    # glibc unmaps a freed 256 MiB block: the second touch faults all 65536 pages again
    assert int(second) > 60000


@pytest.mark.skipif(not _huge_pages_usable(), reason="needs glibc >= 2.35 and THP")
def test_glibc_choice_sets_the_tunable_and_cuts_page_faults():
    preload, tunables, first, second = _child("glibc")
    assert preload == "-" and tunables == "glibc.malloc.hugetlb=1"
    _, off_tunables, off_first, _ = _child("system")
    assert off_tunables == "-"
    # 256 MiB is 65536 pages of 4 KiB; in 2 MiB pages, 128 (THP may fall back for a few).
    assert int(off_first) > 60000
    assert int(first) < int(off_first) / 8 and int(second) < int(off_first) / 8
