"""Where each program of a study command stands, and its training time left (no jax).

``python study.py <the block's arguments> status=true`` reads each selected program's
folder: evaluated, training (chunks done of the run's total, seconds per chunk, the last
checkpoint) or not started. The time left is the chunks to go times the median of the
last few chunks' times, so a first timed chunk already gives an estimate and one slow
chunk (a paused or shared machine) does not swing it; evaluation is not counted.
"""

from __future__ import annotations

import os
import statistics

from mjx_dreamer import config as C

RECENT = 5  # chunks whose median time prices the ones to go


def program_status(run_dir: str) -> dict:
    """One program folder -> {"state", "chunks_done", "chunks", "s_per_chunk", "left_s",
    "checkpoint_steps"} (state: evaluated, training or not started)."""
    from mjx_dreamer.run import checkpoint, files, rundir

    if os.path.exists(os.path.join(run_dir, rundir.EVAL_FILE)):
        return {"state": "evaluated"}
    if not os.path.exists(os.path.join(run_dir, rundir.CONFIG)):
        return {"state": "not started"}
    cfg = rundir.read_config(run_dir)
    metrics = os.path.join(run_dir, "metrics.jsonl")
    rows = files.read_jsonl(metrics) if os.path.exists(metrics) else []
    # Each chunk's last row counts (a resume writes the chunks past its checkpoint again).
    times = {r["chunk"]: r["time"] for r in rows if r.get("phase") == "train"}
    total = C.num_chunks(cfg)
    done = max(times, default=0)
    recent = [times[c] for c in sorted(times)[-RECENT:]]
    per = statistics.median(recent) if recent else None
    ckpt = os.path.join(run_dir, checkpoint.CHECKPOINT)
    steps = checkpoint.read_meta(ckpt)["env_steps"] if os.path.exists(ckpt) else None
    return {
        "state": "training",
        "chunks_done": done,
        "chunks": total,
        "s_per_chunk": per,
        "left_s": None if per is None else per * max(0, total - done),
        "checkpoint_steps": steps,
    }


def describe(name: str, s: dict) -> str:
    """One status line of a program."""
    if s["state"] != "training":
        return f"[study] {name}: {s['state']}"
    text = f"[study] {name}: chunk {s['chunks_done']} of {s['chunks']}"
    if s["s_per_chunk"] is not None:
        text += (
            f", {s['s_per_chunk']:.1f} s per chunk, about "
            f"{s['left_s'] / 60:.1f} min of training left"
        )
    ck = s["checkpoint_steps"]
    return text + (f" (checkpoint at {ck} env steps)" if ck else " (no checkpoint yet)")


def total_left(left: list[float], together: int = 1) -> float:
    """Training seconds left of the programs to go, in order: study.py together=k trains
    them k at a time, so each group of k costs its longest program's time."""
    return sum(max(left[i : i + together]) for i in range(0, len(left), together))


def report(out: str, names: list[str], together: int = 1) -> list[dict]:
    """Print each named program's status line under out and a total; the statuses."""
    statuses = [program_status(os.path.join(out, n)) for n in names]
    for n, s in zip(names, statuses, strict=True):
        print(describe(n, s), flush=True)
    left = [s.get("left_s") for s in statuses if s["state"] != "evaluated"]
    if left and all(v is not None for v in left):
        at_once = f", {together} at a time" if together > 1 else ""
        mins = total_left(left, together) / 60
        print(f"[study] about {mins:.1f} min of training left in all{at_once}")
    elif left:
        print("[study] programs without a timed chunk yet: no total estimate")
    return statuses
