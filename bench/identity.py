"""Bit-identity of the whole pipeline between two trees (e.g. before and after a refactor).

    python bench/identity.py produce <out> [--root <tree>]   # run the pipeline of <tree>
    python bench/identity.py compare <out_a> <out_b> [--suffix=-name]

`produce` runs the entry scripts of a tree (default: this one) as a user would, on tiny
debug configs: a 2-agent featurized cRSSM CartPole run (train, then resume to a longer
budget), its evaluation and inferred-context evaluation, the report over it, and a
pixel cRSSM run with its dreams. `compare` checks every artifact of two such folders:
training metrics (wall-clock fields left out), every array of the checkpoint and of
the agent file in the tree's flatten order, eval and infer rows, dream PNG bytes and
dreams.json, the report's tables and scores. It prints one line per artifact and
writes bench/results/identity<suffix>.json.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, HERE)  # bench.common and the config of this checkout

from bench.common import parse_options  # noqa: E402
from mjx_dreamer.config.options import opt  # noqa: E402

FEAT = [
    "env=cartpole",
    "model=debug",
    "mode=crssm",
    "setting=dual",
    "seeds=0,42",
    "train.chunk_iters=10",
    "train.checkpoint_every=1",
    "progress=false",
]
PIX = [
    "env=cartpole",
    "obs=pixels",
    "model=debug",
    "mode=crssm",
    "steps=132",
    "train.chunk_iters=2",
    "progress=false",
]
CLOCK = {"time", "fps", "seconds", "started"}  # wall-clock fields: never identical


def produce(out: str, root: str) -> None:
    """Run the pipeline's entry scripts of the tree at root into out."""
    os.makedirs(out, exist_ok=True)
    feat, pix = os.path.join(out, "feat"), os.path.join(out, "pix")
    steps = [
        ("train.py", *FEAT, "steps=164", f"run_dir={feat}"),
        ("train.py", f"resume={feat}", "steps=204"),
        ("eval.py", feat, "episodes=2"),
        ("eval.py", feat, "episodes=2", "context=inferred", "infer_points=5"),
        ("eval.py", "report", feat, "expert=max", f"out={out}/report", "reps=200"),
        ("train.py", *PIX, f"run_dir={pix}"),
        (
            "dream.py",
            pix,
            "episodes=1",
            "steps=12",
            "post_steps=3",
            f"out={pix}/dreams",
        ),
    ]
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "PYTHONPATH": root}
    for script, *args in steps:
        t0 = time.time()
        cmd = [sys.executable, os.path.join(root, script), *args]
        done = subprocess.run(cmd, cwd=root, env=env, capture_output=True, text=True)
        print(
            f"{script} {' '.join(args)}: exit {done.returncode}, {time.time() - t0:.0f} s"
        )
        if done.returncode:
            sys.exit(done.stderr[-3000:])


def _arrays(path: str) -> list[np.ndarray]:
    """A checkpoint file's arrays in the saved tree's flatten order (any format)."""
    from flax import serialization

    with open(path, "rb") as f:
        data = f.read()
    if data.startswith(b"mjx-dreamer-sha256:"):
        data = data[data.index(b"\n") + 1 :]
    tree = serialization.msgpack_restore(data)
    leaves = tree["leaves"]
    if isinstance(leaves, dict) and all(k.isdigit() for k in leaves):
        return [leaves[str(i)] for i in range(len(leaves))]
    return [leaves[k] for k in tree["order"]]  # path-keyed: its saved flatten order


def _rows(path: str) -> list:
    """JSON lines (or one JSON file) with the wall-clock fields and paths left out."""
    with open(path) as f:
        text = f.read()
    if path.endswith(".json"):
        return [_strip(json.loads(text))]
    rows = [json.loads(x) for x in text.splitlines() if x.strip()]
    return [_strip(r) for r in rows]


def _strip(x):
    if isinstance(x, dict):
        return {
            k: _strip(v)
            for k, v in x.items()
            if k not in CLOCK and k not in ("out", "run_dir", "path")
        }
    if isinstance(x, list):
        return [_strip(v) for v in x]
    return x


def _same_arrays(a: str, b: str) -> tuple[bool, str]:
    xa, xb = _arrays(a), _arrays(b)
    if len(xa) != len(xb):
        return False, f"{len(xa)} vs {len(xb)} arrays"
    bad = [
        i
        for i, (u, v) in enumerate(zip(xa, xb, strict=True))
        if u.shape != v.shape or u.dtype != v.dtype or u.tobytes() != v.tobytes()
    ]
    return not bad, f"{len(xa)} arrays" + (f", {len(bad)} differ" if bad else "")


def _same_bytes(a: str, b: str) -> tuple[bool, str]:
    ha = hashlib.sha256(open(a, "rb").read()).hexdigest()
    hb = hashlib.sha256(open(b, "rb").read()).hexdigest()
    return ha == hb, ha[:12]


def _same_rows(a: str, b: str) -> tuple[bool, str]:
    ra, rb = _rows(a), _rows(b)
    return ra == rb, f"{len(ra)} rows"


def compare(a: str, b: str) -> list[dict]:
    """Every artifact of two produce folders: (name, identical, detail)."""
    checks = [
        ("feat/metrics.jsonl", _same_rows),
        ("feat/checkpoint.msgpack", _same_arrays),
        ("feat/agent.msgpack", _same_arrays),
        ("feat/eval.jsonl", _same_rows),
        ("feat/infer.jsonl", _same_rows),
        ("report/table.md", _same_bytes),
        ("report/table.csv", _same_bytes),
        ("report/scores.json", _same_rows),
        ("pix/metrics.jsonl", _same_rows),
        ("pix/checkpoint.msgpack", _same_arrays),
        ("pix/agent.msgpack", _same_arrays),
        ("pix/dreams/dreams.json", _same_rows),
    ]
    dreams = sorted(
        n for n in os.listdir(os.path.join(a, "pix", "dreams")) if n.endswith(".png")
    )
    checks += [(f"pix/dreams/{n}", _same_bytes) for n in dreams]
    out = []
    for name, check in checks:
        pa, pb = os.path.join(a, name), os.path.join(b, name)
        if not (os.path.exists(pa) and os.path.exists(pb)):
            out.append(dict(artifact=name, identical=False, detail="missing"))
            continue
        same, detail = check(pa, pb)
        out.append(dict(artifact=name, identical=bool(same), detail=detail))
    return out


@dataclasses.dataclass(frozen=True)
class Options:
    root: str = opt(HERE, "the tree whose scripts produce runs (produce)")
    suffix: str = opt("", "JSON name suffix (compare)")


def main() -> int:
    got = parse_options(
        Options, None, __doc__, positional=True, words="produce <out> | compare <a> <b>"
    )
    args, words = got.options, got.words
    if words[:1] == ["produce"] and len(words) == 2:
        produce(os.path.abspath(words[1]), os.path.abspath(args.root))
        return 0
    if words[:1] != ["compare"] or len(words) != 3:
        sys.exit("usage: python bench/identity.py produce <out> | compare <a> <b>")
    a, b = words[1:]
    rows = compare(a, b)
    for r in rows:
        print(
            f"{'same' if r['identical'] else 'DIFF':4}  {r['artifact']:40} {r['detail']}"
        )
    path = os.path.join(HERE, "bench", "results", f"identity{args.suffix}.json")
    meta = dict(a=os.path.basename(a), b=os.path.basename(b), date=time.strftime("%F"))
    with open(path, "w") as f:
        json.dump(dict(meta, artifacts=rows), f, indent=1)
    print(f"{sum(r['identical'] for r in rows)} of {len(rows)} identical -> {path}")
    return 0 if all(r["identical"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
