"""Dreams of many worlds: ``python dream.py <run dir> [<run dir> ...] [key=value ...]``.

    python dream.py runs/a [contexts=0.1,1.0] [counterfactual=0.5] [episodes=2] [agent=0]
                    [out=<dir>] [post_steps=5] [steps=100] [columns=24] [dim=length]
                    [seed=0] [deterministic=false]

Per run: episodes in each factual context (trained policy), the posterior over the first
post_steps rows, then open-loop imagination with the recorded actions, decoded under each
conditioning context (the factual ones plus counterfactual=...; 'none' = factual only).
contexts are values of dim (default: the last context dim, CartPole's pole length) or
full vectors g:l. Writes PNG strips and GIFs (truth / model / (model-truth+1)/2; green
border = posterior, red = imagined, black bar = predicted termination) and dreams.json
to out (default <run>/dreams; with several runs out/<run name>), and prints the
pole-length table (CartPole pixels; L measured as pole_extent_px / 40).
"""

from __future__ import annotations

import os
import sys

KEYS = {
    "contexts": str,
    "counterfactual": str,
    "episodes": int,
    "agent": int,
    "out": str,
    "post_steps": int,
    "steps": int,
    "columns": int,
    "dim": str,
    "seed": int,
    "deterministic": bool,
}


def _parse(argv: list[str]) -> tuple[list[str], dict]:
    from mjx_dreamer.config import parse_script_args

    dirs, opts = parse_script_args(argv, KEYS, "dream.py")
    for d in dirs:
        if not os.path.isdir(d):
            raise ValueError(f"{d} is not a directory")
    return dirs, opts


def main(argv: list[str]) -> int:
    if any(a in ("-h", "--help", "help") for a in argv):
        print(__doc__)
        return 0
    try:
        dirs, opts = _parse(argv)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    from mjx_dreamer.sharding import use_host_devices

    use_host_devices()  # before jax starts: one XLA CPU device per core
    from mjx_dreamer import dreams, io

    io.enable_compile_cache()

    summaries = []
    try:
        for d in dirs:
            o = dict(opts)
            if "out" in o and len(dirs) > 1:
                o["out"] = os.path.join(o["out"], os.path.basename(os.path.normpath(d)))
            summaries.append(dreams.dream_run(d, **o))
            print(f"{d}: {len(summaries[-1]['pairs'])} pairs -> {summaries[-1]['out']}")
    except (ValueError, OSError, io.CheckpointError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(dreams.table(summaries))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
