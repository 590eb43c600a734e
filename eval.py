"""Evaluate runs on the 84-context grid, or report: ``python eval.py <run dir> [...]``.

python eval.py runs/a runs/b [episodes=50] [deterministic=true] [random=false]
python eval.py runs/a context=inferred [infer_points=11] [infer_estimate=mean|argmax]
    [infer_forget=1.0] [infer_warmup=0]   # cRSSM / concat: infer the context -> infer.jsonl
python eval.py report runs/a runs/b ... [out=report_dir]
"""

from __future__ import annotations

import sys

KEYS = {"episodes": int, "deterministic": bool, "random": bool, "seed": int}
KEYS |= {"context": str, "infer_points": int, "infer_estimate": str}
KEYS |= {"infer_forget": float, "infer_warmup": int}
CONTEXT_SOURCES = ("given", "inferred")


def _parse(argv: list[str]) -> tuple[list[str], dict]:
    from mjx_dreamer.config import parse_script_args

    return parse_script_args(argv, KEYS, "eval.py", prefix="eval.")


def main(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        return 0
    if argv[0] == "report":
        from mjx_dreamer import report

        return report.main(argv[1:]) or 0
    from mjx_dreamer import sharding

    sharding.setup()  # before jax starts: a CPU device per core; multi-process job
    from mjx_dreamer import eval_run, io
    from mjx_dreamer.config import ConfigError

    try:
        dirs, opts = _parse(argv)
        source = opts.get("context", "given")
        if source not in CONTEXT_SOURCES:
            raise ConfigError(f"context={source!r}: choose given or inferred")
        if source == "inferred" or any(k.startswith("infer_") for k in opts):
            return _inferred(dirs, opts, source)
    except ConfigError as e:  # bad input: one line, exit 2, before any compile
        print(f"error: {e}", file=sys.stderr)
        return 2
    try:
        io.enable_compile_cache()
        for d in dirs:
            info = eval_run.evaluate_run(
                d,
                episodes=opts.get("episodes", 50),
                deterministic=opts.get("deterministic", False),
                random_baseline=opts.get("random", True),
                seed=opts.get("seed", 0),
            )
            print(
                f"{d}: {info['agents']} agents x {info['contexts']} contexts x "
                f"{info['episodes']} episodes in {info['seconds']:.1f} s -> {eval_run.EVAL_FILE}"
            )
    except (ValueError, io.CheckpointError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    return 0


def _inferred(dirs: list[str], opts: dict, source: str) -> int:
    """context=inferred: every run's agents, the context inferred -> <run>/infer.jsonl."""
    from mjx_dreamer import infer, infer_eval, io
    from mjx_dreamer.config import ConfigError

    if source != "inferred":
        raise ConfigError("infer_* options need context=inferred")
    spec = infer.InferSpec(
        points=opts.get("infer_points", 11),
        forget=opts.get("infer_forget", 1.0),
        estimate=opts.get("infer_estimate", "mean"),
        warmup=opts.get("infer_warmup", 0),
    )
    try:
        infer.check_spec(spec)
        for d in dirs:
            infer_eval.check_run(d)
    except ValueError as e:
        raise ConfigError(str(e)) from None
    try:
        io.enable_compile_cache()
        for d in dirs:
            info = infer_eval.evaluate_inferred(
                d,
                episodes=opts.get("episodes", 50),
                deterministic=opts.get("deterministic", False),
                seed=opts.get("seed", 0),
                spec=spec,
            )
            print(
                f"{d}: {info['agents']} agents x {info['contexts']} contexts x "
                f"{info['episodes']} episodes, context inferred over "
                f"{info['candidates']} candidates in {info['seconds']:.1f} s -> "
                f"{infer_eval.INFER_FILE}"
            )
    except (ValueError, io.CheckpointError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
