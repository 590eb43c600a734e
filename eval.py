"""Evaluate runs on the 84-context grid, or build the report from their eval.jsonl.

usage: python eval.py <run dir> [<run dir> ...] [key=value ...]
       python eval.py report <run dir | eval.jsonl> [...] [key=value ...]

evaluation keys (default):
  episodes=50          episodes per (agent, context)
  seed=0               seed of the evaluation episodes (same seed: the same eval.jsonl)
  deterministic=false  act with the policy's mode instead of sampling actions
  random=true          also run the uniform random policy at the 20 expert contexts for
                       seeds 0,42,1337,13,71 (the report's random baseline)
  context=given        given | inferred: cRSSM / concat agents infer the context from the
                       episode (world-model likelihood over candidates) -> infer.jsonl
  infer_points=11      candidates per context dimension the agent was trained to vary
  infer_estimate=mean  mean (posterior-weighted) | argmax
  infer_forget=1.0     decay of the accumulated evidence per step (1 = none)
  infer_warmup=0       steps the agent acts with the default context first
Writes <run dir>/eval.jsonl: one row per (agent, context) with every episode's return.
"""

from __future__ import annotations

import os
import sys

KEYS = {"episodes": int, "deterministic": bool, "random": bool, "seed": int}
KEYS |= {"context": str, "infer_points": int, "infer_estimate": str}
KEYS |= {"infer_forget": float, "infer_warmup": int}
CONTEXT_SOURCES = ("given", "inferred")


def _parse(argv: list[str]) -> tuple[list[str], dict]:
    """(run dirs, options), checked without jax: every dir holds a run and a checkpoint."""
    from mjx_dreamer import config as C
    from mjx_dreamer.cli import common

    dirs, opts = common.parse_script_args(argv, KEYS, "eval.py", prefix="eval.")
    if opts.get("episodes", 50) < 1:
        raise C.ConfigError(f"episodes must be >= 1, got {opts['episodes']}")
    source = opts.get("context", "given")
    if source not in CONTEXT_SOURCES:
        raise C.ConfigError(f"context={source!r}: choose given or inferred")
    if source != "inferred" and any(k.startswith("infer_") for k in opts):
        raise C.ConfigError("infer_* options need context=inferred")
    for d in dirs:
        common.read_run_config(d)
    return dirs, opts


def help_text() -> str:
    from mjx_dreamer.analysis import report
    from mjx_dreamer.cli import common

    return "\n".join(
        [__doc__.strip(), "", report.HELP, "", common.EXIT_TEXT, common.LOG_TEXT]
    )


def main(argv: list[str]) -> int:
    from mjx_dreamer import config as C
    from mjx_dreamer.cli import common
    from mjx_dreamer.run import checkpoint, files

    if not argv:
        print(__doc__.strip().split("\n\n")[1], file=sys.stderr)
        return common.BAD_INPUT
    if argv[0] in ("-h", "--help", "help"):
        print(help_text())
        return common.OK
    if argv[0] == "report":
        from mjx_dreamer.analysis import report

        return report.main(argv[1:])
    try:
        dirs, opts = _parse(argv)
        for d in dirs:  # a damaged checkpoint is refused before any is evaluated
            if os.path.exists(
                path := checkpoint.acting_file(d)
            ):  # else load_run says why
                files.verify_checked(path)
    except (C.ConfigError, files.CheckpointError, OSError) as e:
        common.error(e)
        return common.BAD_INPUT
    common.quiet_xla_log()
    from mjx_dreamer.run import sharding

    sharding.setup()  # before jax starts: a CPU device per core; multi-process job
    from mjx_dreamer.run import evaluation

    files.enable_compile_cache()
    if opts.get("context") == "inferred":
        return _inferred(dirs, opts)

    def given(d: str) -> str:
        info = evaluation.evaluate_run(
            d,
            episodes=opts.get("episodes", 50),
            deterministic=opts.get("deterministic", False),
            random_baseline=opts.get("random", True),
            seed=opts.get("seed", 0),
        )
        return (
            f"{d}: {info['agents']} agents x {info['contexts']} contexts x "
            f"{info['episodes']} episodes in {info['seconds']:.1f} s -> {evaluation.EVAL_FILE}"
        )

    return _each(dirs, given)


def _each(dirs: list[str], evaluate) -> int:
    """evaluate(d) -> its line, for every run dir; errors as one line and exit code."""
    from mjx_dreamer.cli import common
    from mjx_dreamer.run import files

    for d in dirs:
        try:
            print(evaluate(d))
        except files.CheckpointError as e:  # e.g. a checkpoint the config does not fit
            common.error(e)
            return common.BAD_INPUT
        except ValueError as e:
            common.error(e)
            return common.FAILED
    return common.OK


def _inferred(dirs: list[str], opts: dict) -> int:
    """context=inferred: every run's agents, the context inferred -> <run>/infer.jsonl."""
    from mjx_dreamer.cli import common
    from mjx_dreamer.loop import infer
    from mjx_dreamer.run import inference

    spec = infer.InferSpec(
        points=opts.get("infer_points", 11),
        forget=opts.get("infer_forget", 1.0),
        estimate=opts.get("infer_estimate", "mean"),
        warmup=opts.get("infer_warmup", 0),
    )
    try:  # before anything is compiled
        infer.check_spec(spec)
        for d in dirs:
            inference.check_run(d)
    except ValueError as e:
        common.error(e)
        return common.BAD_INPUT

    def inferred(d: str) -> str:
        info = inference.evaluate_inferred(
            d,
            episodes=opts.get("episodes", 50),
            deterministic=opts.get("deterministic", False),
            seed=opts.get("seed", 0),
            spec=spec,
        )
        return (
            f"{d}: {info['agents']} agents x {info['contexts']} contexts x "
            f"{info['episodes']} episodes, context inferred over "
            f"{info['candidates']} candidates in {info['seconds']:.1f} s -> "
            f"{inference.INFER_FILE}"
        )

    return _each(dirs, inferred)


if __name__ == "__main__":
    from mjx_dreamer.run.hostmem import use_fast_malloc

    use_fast_malloc()  # re-exec once with a caching malloc for XLA's CPU buffers
    sys.exit(main(sys.argv[1:]))
