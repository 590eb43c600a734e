"""python eval.py report <run dir | eval.jsonl> [...] [key=value ...]: the paper-style
report (Table 1, Fig. 2/3 plots, POI, claims.md) from evaluation files.

Inputs: eval.jsonl files, or directories searched for eval*.jsonl[.gz] (a run directory
without one is refused: evaluate it first). Random baseline at an expert context: the
uniform random policy's mean return per seed (seeds 0,42,1337,13,71, every distinct
row's episodes pooled), max over seeds, whichever runs are given; random=first takes it
from the first input that has random rows (docs/study.md, "Reports over pieces").
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
from typing import Literal

from mjx_dreamer.cli import common
from mjx_dreamer.config import options
from mjx_dreamer.config.options import POS, opt
from mjx_dreamer.run import files


@dataclasses.dataclass(frozen=True)
class ReportOptions:
    """The report's keys."""

    out: str = opt(
        "report", "output directory: table.md, table.csv, scores.json, claims.md, *.png"
    )
    reps: int = opt(2000, "bootstrap replicates of each 95% CI", POS)
    seed: int = opt(0, "bootstrap seed (the evaluation seed is eval.py's seed=)")
    tie: Literal["first", "last"] = opt(
        "first", "the expert a nearest-expert tie goes to"
    )
    drop_seed: int | None = opt(
        None,
        "none or a run index: drop that run from 10-run aggregate blocks",
        options.NONNEG,
    )
    policy: Literal["sampled", "deterministic"] = opt(
        "sampled", "which evaluation rows are scored"
    )
    expert: Literal["measured", "max"] = opt(
        "measured", "trained expert runs, or the env's maximum return"
    )
    random: Literal["all", "first"] = opt(
        "all",
        "random baseline from every input (refused where they differ) or the first's",
    )


def parse(argv: list[str]) -> tuple[list[str], ReportOptions]:
    """(input paths, options): words are inputs; an existing path with '=' is one too."""
    argv = [f"./{a}" if "=" in a and os.path.exists(a) else a for a in argv]
    got = options.parse(ReportOptions, argv, positional=True)
    if not got.words:
        raise options.ConfigError(
            "give eval.jsonl files or run directories (see --help)"
        )
    files.check_writable(got.options.out, "out")
    return got.words, got.options


def run(parsed: tuple[list[str], ReportOptions]) -> int:
    """Build the report and its claims."""
    from mjx_dreamer.analysis import claims_md, report

    paths, o = parsed
    try:
        out = report.build_report(
            paths,
            out_dir=o.out,
            reps=o.reps,
            seed=o.seed,
            tie=o.tie,
            drop_seed_index=o.drop_seed,
            policy=o.policy,
            expert=o.expert,
            random=o.random,
        )
    except (report.ReportError, OSError) as e:
        raise common.Refused(e) from None
    for note in out["notes"]:
        if "WARNING" in note:  # 'walker: WARNING expert ...' -> 'walker: warning: ...'
            print(note.replace("WARNING ", "warning: ", 1), file=sys.stderr)
    common.say(f"report: {o.out}/table.md ({len(out['cells'])} cells)")
    with open(os.path.join(o.out, "scores.json")) as f:
        path = claims_md.write(o.out, json.load(f), o.reps, o.seed)
    common.say(f"claims: {path}")
    return common.OK


def keys_text() -> str:
    """The report's keys and inputs, as eval.py --help shows them."""
    lines = ["report keys (default, meaning):", *options.help_lines(ReportOptions)]
    return "\n".join([*lines, *__doc__.strip().split("\n\n")[1:]])


def help_text() -> str:
    return common.usage(__doc__.split("\n\n")[0], None, "", keys_text())


def main(argv: list[str] | None = None) -> int:
    """The report's exit status (no jax setup: it scores files)."""
    return common.main(argv, parse, run, help_text, jax=False)
