"""Evaluate runs on the 84-context grid, or report: ``python eval.py <run dir> [...]``.

python eval.py runs/a runs/b [episodes=50] [deterministic=true] [random=false]
python eval.py report runs/a runs/b ... [out=report_dir]
"""

from __future__ import annotations

import sys

KEYS = {"episodes": int, "deterministic": bool, "random": bool, "seed": int}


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

    try:
        dirs, opts = _parse(argv)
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


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
