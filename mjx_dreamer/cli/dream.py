"""Dreams of many worlds: ``python dream.py <run dir> [<run dir> ...] [key=value ...]``.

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

import dataclasses
import os

import envs
from mjx_dreamer.cli import common
from mjx_dreamer.config import options
from mjx_dreamer.config.options import POS, opt
from mjx_dreamer.config.specs import agent_specs
from mjx_dreamer.loop.dream_plan import make_plan
from mjx_dreamer.run import checkpoint, files, rundir


@dataclasses.dataclass(frozen=True)
class DreamOptions:
    """dream.py's keys."""

    contexts: str = opt("0.1,1.0", "factual contexts: values of dim, or g:l vectors")
    counterfactual: str = opt(
        "", "more conditioning contexts (as contexts); none = factual only"
    )
    episodes: int = opt(2, "episodes per factual context", POS)
    agent: int = opt(
        0, "which agent of the run (the run's agent order)", options.NONNEG
    )
    out: str = opt("", "output folder (default <run>/dreams)")
    post_steps: int = opt(5, "rows observed by the posterior before imagining", POS)
    steps: int = opt(100, "rows per episode (> post_steps)", POS)
    columns: int = opt(24, "frames per PNG strip", POS)
    dim: str = opt("", "the context dim contexts= gives values of (default: the last)")
    seed: int = opt(0, "seed of the episodes and the dreams")
    deterministic: bool | None = opt(
        None, "act with the policy's mode (default: the run's train.deterministic_eval)"
    )


def parse(argv: list[str]) -> tuple[list[str], DreamOptions]:
    """(run dirs, options), every one checked before jax is imported."""
    got = options.parse(DreamOptions, argv, positional=True)
    dirs, o = got.words, got.options
    if not dirs:
        raise options.ConfigError(
            "give at least one run directory (see python dream.py --help)"
        )
    for d in dirs:
        cfg = rundir.read_config(d, need_checkpoint=True)
        space = envs.context_space(cfg.env.name)
        try:  # the same plan dream_run makes: contexts, dims, steps
            make_plan(
                space,
                o.contexts,
                o.counterfactual,
                o.dim,
                o.episodes,
                o.post_steps,
                o.steps,
            )
        except ValueError as e:
            raise common.Refused(e) from None
        agents = len(agent_specs(cfg, space))
        if not o.agent < agents:
            raise common.Refused(
                f"agent={o.agent} is out of range (the run has {agents})"
            )
        if os.path.exists(path := checkpoint.acting_file(d)):  # else load_run says why
            files.verify_checked(path)
        files.check_writable(o.out or os.path.join(d, "dreams"), "out")
    return dirs, o


def run(parsed: tuple[list[str], DreamOptions]) -> int:
    """Dream every run, then print the pole-length table."""
    from mjx_dreamer.analysis import dreams

    dirs, o = parsed
    kw = dataclasses.asdict(o)
    summaries = []
    for d in dirs:
        if o.out and len(dirs) > 1:
            kw["out"] = os.path.join(o.out, os.path.basename(os.path.normpath(d)))
        try:
            summaries.append(dreams.dream_run(d, **kw))
        except ValueError as e:  # refused by the run's own checks
            raise common.Refused(e) from None
        except OSError as e:  # e.g. out= cannot be written
            raise common.Failed(e) from None
        common.say(
            f"{d}: {len(summaries[-1]['pairs'])} pairs -> {summaries[-1]['out']}"
        )
    common.say(dreams.table(summaries))
    return common.OK


def help_text() -> str:
    return common.usage(__doc__, DreamOptions)


def main(argv: list[str] | None = None) -> int:
    """dream.py's exit status."""
    return common.main(argv, parse, run, help_text)


def script() -> None:
    """The installed ``mjx-dream`` command (and ``python dream.py``): main with the caching malloc."""
    common.entry(main)
