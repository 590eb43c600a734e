"""Return against wall time for several presets: each runs train.py for a wall budget.

    python -m bench.learn --name cartpole-cpu --minutes 10 --target 475 \
        --preset "cpu: env=cartpole mode=default setting=default model=cpu steps=60000" \
        --preset "..."

Each preset is `label: key=value ...` (train.py arguments). It runs in its own process,
is stopped after --minutes, and its metrics.jsonl gives the curve (cumulative chunk
wall time incl. compile, env steps, mean training-episode return). Prints a table and
writes bench/results/learn-<name>-<platform>-<date>.json.
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# `python bench/<script>.py`: the repository first (bench/envs.py is not envs).
sys.path.insert(0, ROOT)

from bench.common import parse_options, write_result  # noqa: E402
from mjx_dreamer.config.options import opt  # noqa: E402
from mjx_dreamer.run import files  # noqa: E402


def curve(run_dir: str) -> list[dict]:
    """[(wall s, env steps, mean return)] per chunk from a run's metrics.jsonl."""
    path = os.path.join(run_dir, "metrics.jsonl")
    rows = files.read_jsonl(path) if os.path.exists(path) else []
    wall, out = 0.0, []
    for r in rows:
        wall += r["time"]
        per_agent = r.get("per_agent", {}).get("env/return")  # seeds=... runs
        out.append(
            {
                "wall_s": wall,
                "env_steps": r["env_steps"],
                "return": r.get("env/return"),
                "agent_returns": per_agent,
            }
        )
    return out


def first_reaching(points: list[dict], target: float) -> dict | None:
    return next((p for p in points if (p["return"] or 0.0) >= target), None)


def agents_reaching(points: list[dict], target: float) -> list[dict | None]:
    """Per agent of a seeds=... run: the first point where its own return >= target."""
    n = max((len(p["agent_returns"] or []) for p in points), default=0)
    return [
        next(
            (
                {"wall_s": p["wall_s"], "env_steps": p["env_steps"], "return": rs[i]}
                for p in points
                if (rs := p["agent_returns"]) and rs[i] is not None and rs[i] >= target
            ),
            None,
        )
        for i in range(n)
    ]


def run_preset(label: str, args: list[str], minutes: float, out_dir: str) -> dict:
    run_dir = os.path.join(out_dir, label)
    if os.path.exists(run_dir):  # its curve would be an older run's
        sys.exit(f"error: {run_dir} exists: pick another --name or remove it")
    cmd = [sys.executable, "train.py", *args, f"run_dir={run_dir}", "progress=false"]
    t0 = time.time()
    try:
        proc = subprocess.run(
            cmd, cwd=ROOT, timeout=minutes * 60, capture_output=True, text=True
        )
        status = "finished" if proc.returncode == 0 else f"exit {proc.returncode}"
        if proc.returncode:
            print(proc.stderr[-2000:], file=sys.stderr)
    except subprocess.TimeoutExpired:
        status = "stopped at the wall budget"
    return {
        "label": label,
        "args": args,
        "status": status,
        "process_seconds": time.time() - t0,
        "curve": curve(run_dir),
    }


@dataclasses.dataclass(frozen=True)
class Options:
    name: str = opt(
        "", "name of the study: runs/learn/<name>, learn-<name>.json (required)"
    )
    minutes: float = opt(10.0, "wall budget per preset")
    target: float = opt(475.0, "the return whose first reaching is reported")
    preset: tuple[str, ...] = opt(
        (), "'label: k=v ...' (train.py arguments); repeat for more (required)"
    )
    runs: str = opt(os.path.join(ROOT, "runs", "learn"), "folder of the run dirs")
    out: str = opt(os.path.join(ROOT, "bench", "results"), "folder of the JSON")


def main() -> None:
    args = parse_options(
        Options, None, __doc__, repeated=("preset",), required=("name", "preset")
    ).options
    results = []
    for spec in args.preset:
        label, _, rest = spec.partition(":")
        runs = os.path.join(args.runs, args.name)  # labels may repeat across studies
        results.append(run_preset(label.strip(), rest.split(), args.minutes, runs))
    print(
        f"{'preset':>14} {'best':>7} {'final':>7} {'target at (s, steps)':>22}  status"
    )
    for r in results:
        pts = [p for p in r["curve"] if p["return"] is not None]
        best = max((p["return"] for p in pts), default=float("nan"))
        final = pts[-1]["return"] if pts else float("nan")
        hit = first_reaching(pts, args.target)
        r["target_reached"] = hit
        r["agents_reaching"] = agents_reaching(pts, args.target)
        at = f"{hit['wall_s']:.0f} s, {hit['env_steps']}" if hit else "not reached"
        print(f"{r['label']:>14} {best:>7.1f} {final:>7.1f} {at:>22}  {r['status']}")
        for i, a in enumerate(r["agents_reaching"]):
            if a:
                print(f"{'':>14} agent {i} reached it at {a['wall_s']:.0f} s")
    import jax

    path = write_result(
        args.out,
        f"learn-{args.name}",
        jax.devices()[0],
        {"minutes": args.minutes, "target": args.target, "presets": results},
    )
    print("wrote", path)


if __name__ == "__main__":
    main()
