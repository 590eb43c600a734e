"""Where a training chunk's time goes: acting (env steps + policy) against updates.

    python -m bench.chunk_split [--agents 5] [--ratios 128,16] [key=value ...]

A chunk runs q env iterations and p updates per block; p grows with train.train_ratio
and q does not. Timing the same program at two ratios (same agents, same chunk length)
splits a chunk's wall time into t = acting + updates * u by a straight line through
the two points; the split is then given for the first ratio (the protocol's, e.g.
model=cpu's 128). Prints a table and writes bench/results/chunk-split-<platform>-<date>.json.
"""

from __future__ import annotations

import dataclasses
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)  # `python bench/<script>.py`: the repository first

from bench.common import parse_options, refusing_bad_input, write_result  # noqa: E402
from bench.train import jax, measure  # noqa: E402  (sets up malloc and devices first)
from mjx_dreamer import config as C  # noqa: E402
from mjx_dreamer.config import iters_per_chunk  # noqa: E402
from mjx_dreamer.config.options import opt  # noqa: E402


@dataclasses.dataclass(frozen=True)
class Options:
    agents: str = opt("5", "agent counts G, comma-separated (each split on its own)")
    ratios: str = opt(
        "128,16", "two train ratios: the protocol's first, then a low one"
    )
    chunks: int = opt(2, "timed chunks per point (after one compiling chunk)")
    devices: int = opt(0, "devices (0 = all that divide G)")
    suffix: str = opt("", "appended to the JSON file name")


def split(base: C.Config, agents: int, ratios: list[float], chunks: int, devices: int):
    """{agents, points, acting_s, update_s, ...} for one agent count."""
    points = []
    for r in ratios:
        cfg = dataclasses.replace(
            base, train=dataclasses.replace(base.train, train_ratio=r)
        )
        row = measure(cfg, agents, chunks, devices, flops=False)
        points.append({**row, "train_ratio": r})
    (a, b) = points
    n_a, n_b = a["updates_per_chunk"], b["updates_per_chunk"]
    u = (a["chunk_seconds"] - b["chunk_seconds"]) / (n_a - n_b)
    acting = a["chunk_seconds"] - u * n_a
    return {
        "agents": agents,
        "devices": a["devices"],
        "points": points,
        "update_s": u,  # one update of all G agents
        "acting_s_per_chunk": acting,
        "chunk_s": a["chunk_seconds"],
        "acting_share": acting / a["chunk_seconds"],
        "update_share": u * n_a / a["chunk_seconds"],
        "env_iterations_per_chunk": iters_per_chunk(base),
    }


def main() -> None:
    got = parse_options(Options, None, __doc__, rest=True)
    args, overrides = got.options, got.rest
    ratios = [float(x) for x in args.ratios.split(",")]
    with refusing_bad_input():
        if len(ratios) != 2 or ratios[0] <= ratios[1]:
            raise C.ConfigError("--ratios takes two train ratios, the larger first")
        base = C.parse(overrides)
    rows = [
        split(base, int(g), ratios, args.chunks, args.devices)
        for g in args.agents.split(",")
    ]
    print(f"config: {' '.join(overrides)}  ratios {ratios}")
    print(
        f"{'agents':>6} {'dev':>4} {'chunk s':>8} {'acting s':>9} {'update ms':>10} "
        f"{'acting %':>9} {'updates %':>10}"
    )
    for r in rows:
        print(
            f"{r['agents']:>6} {r['devices']:>4} {r['chunk_s']:>8.2f} "
            f"{r['acting_s_per_chunk']:>9.2f} {1e3 * r['update_s']:>10.1f} "
            f"{100 * r['acting_share']:>9.1f} {100 * r['update_share']:>10.1f}"
        )
    path = write_result(
        os.path.join(ROOT, "bench", "results"),
        f"chunk-split{args.suffix}",
        jax.devices()[0],
        {"overrides": overrides, "ratios": ratios, "rows": rows},
    )
    print("wrote", path)


if __name__ == "__main__":
    main()
