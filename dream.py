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

import math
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


def _context_values(spec: str, key: str, bounds, dim: int) -> None:
    """Check a contexts= / counterfactual= spec against the env's physical bounds."""
    for item in (s.strip() for s in spec.split(",")):
        if not item:
            continue
        try:
            vals = [float(v) for v in item.split(":")]
        except ValueError:
            raise ValueError(
                f"{key}: context {item!r} is not a number or g:l"
            ) from None
        if len(vals) not in (1, len(bounds)):
            raise ValueError(f"{key}: context {item!r} needs 1 or {len(bounds)} values")
        dims = [dim] if len(vals) == 1 else range(len(bounds))
        for d, v in zip(dims, vals, strict=True):
            name, lo, strict = bounds[d]
            if not math.isfinite(v) or (v <= lo if strict else v < lo):
                op = ">" if strict else ">="
                raise ValueError(
                    f"{key}: non-physical context: {name}={v} (must be {op} {lo})"
                )


def _parse(argv: list[str]) -> tuple[list[str], dict]:
    """(run dirs, options), every one checked before jax is imported."""
    from mjx_dreamer.cli import common
    from mjx_dreamer.config import CONTEXT_BOUNDS
    from mjx_dreamer.run.specs import agent_specs

    dirs, opts = common.parse_script_args(argv, KEYS, "dream.py")
    post, steps = opts.get("post_steps", 5), opts.get("steps", 100)
    if post < 1 or steps <= post or opts.get("episodes", 2) < 1:
        raise ValueError("need post_steps >= 1, steps > post_steps and episodes >= 1")
    if opts.get("columns", 24) < 1:
        raise ValueError(f"columns must be >= 1, got {opts['columns']}")
    for d in dirs:
        cfg = common.read_run_config(d)
        bounds = CONTEXT_BOUNDS[cfg.env.name]
        names = [b[0] for b in bounds]
        dim = opts.get("dim", "")
        if dim and dim not in names and dim not in map(str, range(len(names))):
            raise ValueError(f"dim={dim!r} is not one of {names} (or an index)")
        d_idx = names.index(dim) if dim in names else int(dim or len(names) - 1)
        for key in ("contexts", "counterfactual"):
            if opts.get(key, "") not in ("", "none"):
                _context_values(opts[key], key, bounds, d_idx)
        agents = len(agent_specs(cfg))
        if not 0 <= opts.get("agent", 0) < agents:
            raise ValueError(
                f"agent={opts['agent']} is out of range (the run has {agents})"
            )
    return dirs, opts


def main(argv: list[str]) -> int:
    from mjx_dreamer.cli import common
    from mjx_dreamer.run import checkpoint, files

    if any(a in ("-h", "--help", "help") for a in argv):
        print("\n".join([__doc__.strip(), "", common.EXIT_TEXT, common.LOG_TEXT]))
        return common.OK
    try:  # every input is checked before jax is imported
        dirs, opts = _parse(argv)
        for d in dirs:  # a damaged checkpoint is refused before anything is built
            if os.path.exists(
                path := checkpoint.acting_file(d)
            ):  # else load_run says why
                files.verify_checked(path)
    except (ValueError, OSError, files.CheckpointError) as e:
        common.error(e)
        return common.BAD_INPUT
    common.quiet_xla_log()
    from mjx_dreamer.run.sharding import use_host_devices

    use_host_devices()  # before jax starts: one XLA CPU device per core
    from mjx_dreamer.analysis import dreams

    files.enable_compile_cache()

    summaries = []
    for d in dirs:
        o = dict(opts)
        if "out" in o and len(dirs) > 1:
            o["out"] = os.path.join(o["out"], os.path.basename(os.path.normpath(d)))
        try:
            summaries.append(dreams.dream_run(d, **o))
        except (
            ValueError,
            files.CheckpointError,
        ) as e:  # refused by the run's own checks
            common.error(e)
            return common.BAD_INPUT
        except OSError as e:  # e.g. out= cannot be written
            common.error(e)
            return common.FAILED
        print(f"{d}: {len(summaries[-1]['pairs'])} pairs -> {summaries[-1]['out']}")
    print(dreams.table(summaries))
    return common.OK


if __name__ == "__main__":
    from mjx_dreamer.run.hostmem import use_fast_malloc

    use_fast_malloc()  # re-exec once with a caching malloc for XLA's CPU buffers
    sys.exit(main(sys.argv[1:]))
