"""Evaluate runs on the 84-context grid, or report: ``python eval.py <run dir> [...]``.

python eval.py runs/a runs/b [episodes=50] [deterministic=true] [random=false]
python eval.py report runs/a runs/b ... [out=report_dir]
"""

from __future__ import annotations

import sys

KEYS = {"episodes": int, "deterministic": bool, "random": bool, "seed": int}


def _parse(argv):
    dirs, opts = [], {}
    for a in argv:
        if "=" not in a:
            dirs.append(a)
            continue
        k, v = a.split("=", 1)
        k = k.removeprefix("eval.")
        if k not in KEYS:
            import difflib

            hint = difflib.get_close_matches(k, KEYS, n=1)
            raise ValueError(
                f"unknown eval key {k!r}"
                + (f"; did you mean {hint[0]!r}?" if hint else "")
            )
        if KEYS[k] is bool:
            opts[k] = v.lower() in ("1", "true", "yes", "on")
        else:
            opts[k] = int(v.replace("_", ""))
    if not dirs:
        raise ValueError("give at least one run directory (see python eval.py --help)")
    return dirs, opts


def main(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        return 0
    if argv[0] == "report":
        from mjx_dreamer import report

        return report.main(argv[1:]) or 0
    try:
        dirs, opts = _parse(argv)
        from mjx_dreamer import eval_run, io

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
