"""What study.py's keep= folder gets (docs/study.md): each finished program's small files,
a study.json that adds this out folder's records to the folder's own, and the report over
every program the folder holds (beside the out folder's own report), so that a block run
in pieces from fresh out folders (a new clone, a GPU host) adds to the kept results
instead of replacing them."""

from __future__ import annotations

import gzip
import json
import os
import shutil

from mjx_dreamer.run import files

KEPT = ("config.json", "eval.jsonl", "metrics.jsonl", "infer.jsonl")
LOG = "study.json"


def keep(src: str, dst: str, names=KEPT) -> None:
    """Copy a run's small result files to dst, the .jsonl ones gzipped (no checkpoint)."""
    os.makedirs(dst, exist_ok=True)
    for name in names:
        path = os.path.join(src, name)
        if not os.path.exists(path):
            continue
        if name.endswith(".jsonl"):
            with (
                open(path, "rb") as f,
                gzip.open(os.path.join(dst, name + ".gz"), "wb") as g,
            ):
                shutil.copyfileobj(f, g)
        else:
            shutil.copy(path, os.path.join(dst, name))


def merged_log(kept: dict, log: dict) -> dict:
    """The kept study.json with an out folder's log over it: every program of either
    (the out folder's record where both have one), the devices of both in order."""
    merged = {
        **kept,
        **{k: v for k, v in log.items() if k not in ("programs", "devices")},
    }
    merged["programs"] = {**kept.get("programs", {}), **log.get("programs", {})}
    devices = list(kept.get("devices", []))
    merged["devices"] = devices + [
        d for d in log.get("devices", []) if d not in devices
    ]
    return merged


def read_log(folder: str) -> dict:
    """folder's study.json, or {} where it has none."""
    path = os.path.join(folder, LOG)
    return json.load(open(path)) if os.path.exists(path) else {}


def keep_log(out: str, dst: str) -> None:
    """Merge out's study.json into dst's (merged_log), written atomically."""
    merged = merged_log(read_log(dst), read_log(out))
    text = json.dumps(merged, indent=1) + "\n"
    files.atomic_write(os.path.join(dst, LOG), text.encode())


def evaluated_dirs(folder: str) -> list[str]:
    """The program folders in folder with an eval.jsonl or a kept eval.jsonl.gz, in the
    order study.json records them (programs it lacks last, sorted): the report's random
    baseline comes from the first of them (random=first), so it stays the same as
    later pieces of a block arrive."""
    has = lambda d: any(
        os.path.exists(os.path.join(folder, d, n))
        for n in ("eval.jsonl", "eval.jsonl.gz")
    )
    names = sorted(os.listdir(folder)) if os.path.isdir(folder) else []
    rank = {n: i for i, n in enumerate(read_log(folder).get("programs", {}))}
    names.sort(key=lambda n: (rank.get(n, len(rank)), n))
    return [os.path.join(folder, n) for n in names if has(n)]


def report_block(
    out: str, kept: str, expert: str, baselines: bool, dirs: list[str]
) -> None:
    """<out>/report over the evaluated program dirs, and with a keep= folder (kept) that
    folder's report over every program it holds, where the report's libraries are
    installed; else the command that makes it elsewhere. Without baselines (out holds no
    random baseline to normalise by) only the kept folder's report."""
    from mjx_dreamer.run import rundir

    rep = os.path.join(out, "report")
    # Pieces of a block evaluated on different hosts hold random baselines that differ
    # in their bits (docs/study.md): the report takes the first program's.
    args = [f"expert={expert}", "random=first"]
    if all("experts" in rundir.read_config(d).setting for d in dirs):
        # Expert runs only normalise: the report needs a method's program beside them.
        print(f"[study] no report yet: {out} holds no evaluated method program")
        return
    if not baselines:
        print(
            f"[study] no report of {out} alone (baselines=false): the report takes the "
            "random baselines of the block's first piece (keep=, or eval.py report with "
            "its folder first)"
        )
    try:  # an offline GPU host may lack the report's libraries (rliable, matplotlib)
        from mjx_dreamer.analysis import report  # noqa: F401
        from mjx_dreamer.cli import report as report_cli
    except ImportError as e:
        if baselines:
            cmd = f"python eval.py report {' '.join(dirs)} {' '.join(args)} out={rep}"
            print(f"[study] no report here ({e}); where it can run: {cmd}")
        return

    def make(inputs: list[str], folder: str) -> None:
        if report_cli.main([*inputs, *args, f"out={os.path.join(folder, 'report')}"]):
            raise ValueError(
                f"the report refused the runs in {folder} (its error is above)"
            )

    if baselines:
        make(dirs, out)
    if not kept:
        return
    keep_log(out, kept)
    held, name = evaluated_dirs(kept), os.path.basename
    if baselines and sorted(map(name, held)) == sorted(map(name, dirs)):
        shutil.copytree(rep, os.path.join(kept, "report"), dirs_exist_ok=True)
        return
    # kept holds programs that out does not (a block run in pieces from fresh out
    # folders): its report covers them all.
    make(held, kept)
