"""Evaluate runs on the 84-context grid, or build the report from their eval.jsonl.

usage: python eval.py <run dir> [<run dir> ...] [key=value ...]
       python eval.py report <run dir | eval.jsonl> [...] [key=value ...]

Writes <run dir>/eval.jsonl: one row per (agent, context) with every episode's return;
with context=inferred, <run dir>/infer.jsonl (cRSSM / concat agents infer the context
from the episode by the world model's likelihood over candidate contexts).
"""

from __future__ import annotations

import dataclasses
import os
from typing import Literal

from mjx_dreamer.cli import common
from mjx_dreamer.config import options
from mjx_dreamer.config.options import NONNEG, POS, Check, at_least, opt
from mjx_dreamer.run import checkpoint, files, rundir


@dataclasses.dataclass(frozen=True)
class EvalOptions:
    """eval.py's keys (also spelled eval.<key>)."""

    episodes: int = opt(50, "episodes per (agent, context)", POS)
    seed: int = opt(0, "seed of the evaluation episodes (same seed: same eval.jsonl)")
    deterministic: bool = opt(False, "act with the policy's mode, not sampled actions")
    random: bool = opt(
        True,
        "also run the uniform random policy at the 20 expert contexts for seeds "
        "0,42,1337,13,71 (the report's random baseline)",
    )
    context: Literal["given", "inferred"] = opt(
        "given", "inferred: the agents infer the context from the episode"
    )
    infer_points: int = opt(
        11,
        "candidates per context dimension the agent was trained to vary",
        at_least(2),
    )
    infer_estimate: Literal["mean", "argmax"] = opt(
        "mean", "mean (posterior-weighted) or argmax of the candidates"
    )
    infer_forget: float = opt(
        1.0,
        "decay of the accumulated evidence per step (1 = none)",
        Check(lambda v: 0 < v <= 1, "in (0, 1]"),
    )
    infer_warmup: int = opt(
        0, "steps the agent acts with the default context first", NONNEG
    )
    infer_chunk: int = opt(
        0,
        "candidates filtered at once per step (0: as many as keep a pass's decoded "
        "frames under 8 GiB; all of them for vector observations)",
        NONNEG,
    )


def parse(argv: list[str]) -> tuple[list[str], EvalOptions]:
    """(run dirs, options), checked without jax: every dir holds a run and a checkpoint
    whose checksum matches."""
    got = options.parse(EvalOptions, argv, positional=True, prefix="eval.")
    opts, dirs = got.options, got.words
    if not dirs:
        raise options.ConfigError(
            "give at least one run directory (see python eval.py --help)"
        )
    infer_keys = sorted(k for k in got.given if k.startswith("infer_"))
    if opts.context != "inferred" and infer_keys:
        raise options.ConfigError(f"{infer_keys[0]} needs context=inferred")
    for d in dirs:
        rundir.read_config(d, need_checkpoint=True)
        files.check_writable(d, "run directory")
        if opts.context == "inferred":
            try:
                rundir.check_inferable(d)
            except ValueError as e:
                raise common.Refused(e) from None
    for d in dirs:  # a damaged checkpoint is refused before any is evaluated
        if os.path.exists(path := checkpoint.acting_file(d)):  # else load_run says why
            files.verify_checked(path)
    return dirs, opts


def _one(d: str, opts: EvalOptions) -> str:
    """Evaluate one run dir -> the line that says what was written."""
    from mjx_dreamer.run import evaluation

    if opts.context == "given":
        info = evaluation.evaluate_run(
            d, opts.episodes, opts.deterministic, opts.random, opts.seed
        )
        return (
            f"{d}: {info['agents']} agents x {info['contexts']} contexts x "
            f"{info['episodes']} episodes in {info['seconds']:.1f} s -> "
            f"{evaluation.EVAL_FILE}"
        )
    from mjx_dreamer.loop import infer
    from mjx_dreamer.run import inference

    spec = infer.InferSpec(
        points=opts.infer_points,
        forget=opts.infer_forget,
        estimate=opts.infer_estimate,
        warmup=opts.infer_warmup,
        chunk=opts.infer_chunk,
    )
    info = inference.evaluate_inferred(
        d, opts.episodes, opts.deterministic, opts.seed, spec=spec
    )
    return (
        f"{d}: {info['agents']} agents x {info['contexts']} contexts x "
        f"{info['episodes']} episodes, context inferred over "
        f"{info['candidates']} candidates ({info['chunk']} at once) in "
        f"{info['seconds']:.1f} s -> "
        f"{inference.INFER_FILE}"
    )


def run(parsed: tuple[list[str], EvalOptions]) -> int:
    """Evaluate every run dir in turn."""
    dirs, opts = parsed
    for d in dirs:
        try:
            common.say(_one(d, opts))
        except ValueError as e:
            raise common.Failed(e) from None
    return common.OK


def help_text() -> str:
    from mjx_dreamer.cli import report

    return common.usage(__doc__, EvalOptions, "", report.keys_text())


def main(argv: list[str] | None = None) -> int:
    """eval.py's exit status; `eval.py report ...` is the report (cli/report.py)."""
    import sys

    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] == "report":
        from mjx_dreamer.cli import report

        return report.main(argv[1:])
    if not argv:
        print(__doc__.strip().split("\n\n")[1], file=sys.stderr)
        return common.BAD_INPUT
    return common.main(argv, parse, run, help_text)


def script() -> None:
    """The installed ``mjx-eval`` command (and ``python eval.py``): main with the caching malloc."""
    common.entry(main)
