"""Evaluate runs on the 84-context grid, or build the report from their eval.jsonl.

usage: python eval.py <run dir> [<run dir> ...] [key=value ...]
       python eval.py report <run dir | eval.jsonl> [...] [key=value ...]

evaluation keys (default):
  episodes=50          episodes per (agent, context)
  seed=0               seed of the evaluation episodes (same seed: the same eval.jsonl)
  deterministic=false  act with the policy's mode instead of sampling actions
  random=true          also run the uniform random policy at the 20 expert contexts for
                       seeds 0,42,1337,13,71 (the report's random baseline)
Writes <run dir>/eval.jsonl: one row per (agent, context) with every episode's return.
"""

from __future__ import annotations

import os
import sys

KEYS = {"episodes": int, "deterministic": bool, "random": bool, "seed": int}


def _parse(argv: list[str]) -> tuple[list[str], dict]:
    """(run dirs, options), checked without jax: every dir holds a run and a checkpoint."""
    from mjx_dreamer import cli
    from mjx_dreamer import config as C

    dirs, opts = cli.parse_script_args(argv, KEYS, "eval.py", prefix="eval.")
    if opts.get("episodes", 50) < 1:
        raise C.ConfigError(f"episodes must be >= 1, got {opts['episodes']}")
    for d in dirs:
        cli.read_run_config(d)
    return dirs, opts


def help_text() -> str:
    from mjx_dreamer import cli, report

    return "\n".join(
        [__doc__.strip(), "", report.HELP, "", cli.EXIT_TEXT, cli.LOG_TEXT]
    )


def main(argv: list[str]) -> int:
    from mjx_dreamer import cli, io
    from mjx_dreamer import config as C

    if not argv:
        print(__doc__.strip().split("\n\n")[1], file=sys.stderr)
        return cli.BAD_INPUT
    if argv[0] in ("-h", "--help", "help"):
        print(help_text())
        return cli.OK
    if argv[0] == "report":
        from mjx_dreamer import report

        return report.main(argv[1:])
    try:
        dirs, opts = _parse(argv)
        for d in dirs:  # a damaged checkpoint is refused before any is evaluated
            if os.path.exists(path := io.acting_file(d)):  # else load_run says why
                io.verify_checked(path)
    except (C.ConfigError, io.CheckpointError, OSError) as e:
        cli.error(e)
        return cli.BAD_INPUT
    cli.quiet_xla_log()
    from mjx_dreamer import sharding

    sharding.setup()  # before jax starts: a CPU device per core; multi-process job
    from mjx_dreamer import eval_run

    io.enable_compile_cache()
    for d in dirs:
        try:
            info = eval_run.evaluate_run(
                d,
                episodes=opts.get("episodes", 50),
                deterministic=opts.get("deterministic", False),
                random_baseline=opts.get("random", True),
                seed=opts.get("seed", 0),
            )
        except io.CheckpointError as e:  # e.g. a checkpoint the config does not fit
            cli.error(e)
            return cli.BAD_INPUT
        except ValueError as e:
            cli.error(e)
            return cli.FAILED
        print(
            f"{d}: {info['agents']} agents x {info['contexts']} contexts x "
            f"{info['episodes']} episodes in {info['seconds']:.1f} s -> {eval_run.EVAL_FILE}"
        )
    return cli.OK


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
