"""The Table-1 blocks that study.py runs: each block's programs, settings and budget.

A block is one (env, obs) row group of Table 1 (docs/study.md); each of its programs is
one vmapped training program of settings x seeds agents.
"""

from __future__ import annotations

from typing import NamedTuple

from mjx_dreamer import config as C

SETTINGS = "single_0,single_1,dual"


class Program(NamedTuple):
    """One vmapped training program of a block."""

    name: str  # run dir name inside the block's out dir
    mode: str
    setting: str  # comma-separated settings, agents setting-major
    seeds: int = 0  # 0 = the block's seed count


class Block(NamedTuple):
    env: str
    obs: str
    expert: str  # report normalisation: max (CartPole: 500) | measured (expert runs)
    programs: tuple[Program, ...]
    steps: int = 0  # env steps per agent; 0 = the paper's budget


# cRSSM second: a block cut short still holds the paper's method and its two baselines.
_MODES = (
    Program("hidden", "hidden", "default," + SETTINGS),  # default agents ride along
    Program("crssm", "crssm", SETTINGS),
    Program("concat", "concat", SETTINGS),
)
BLOCKS = {
    "cartpole-features": Block("cartpole", "features", "max", _MODES),
    "cartpole-pixels": Block("cartpole", "pixels", "max", _MODES),
    # The paper's appendix table: Walker at 100k steps, experts at the same budget.
    "walker-features": Block(
        "walker",
        "features",
        "measured",
        (*_MODES, Program("experts", "hidden", "experts", seeds=5)),
        steps=100_000,
    ),
}
# Training return at which an agent counts as converged: CartPole's maximum is 500;
# Walker has no such threshold (its convergence records the last and best returns).
TARGETS = {"cartpole": 475.0}


def programs(block: Block, settings: str = "", only: str = "") -> tuple[Program, ...]:
    """The block's programs, or with settings="a,b" a slice of them: each program
    restricted to those settings and named after them (e.g. ``crssm-single_1``), so that
    slices run one at a time accumulate in one out folder (the CPU protocol); with
    only="crssm,..." just those of the programs (by mode program name)."""
    names = [p.name for p in block.programs]
    bad = [n for n in only.split(",") if n and n not in names]
    if bad:
        raise C.ConfigError(f"programs: {bad} not in this block's programs {names}")
    if only:
        block = block._replace(
            programs=tuple(p for p in block.programs if p.name in only.split(","))
        )
    if not settings:
        return block.programs
    want = settings.split(",")
    known = sorted({s for p in block.programs for s in p.setting.split(",")})
    bad = [s for s in want if s not in known]
    if bad:
        raise C.ConfigError(f"settings: {bad} not in this block's settings {known}")
    out = []
    for p in block.programs:
        sel = [s for s in p.setting.split(",") if s in want]
        if sel:
            name = f"{p.name}-{'+'.join(sel)}"
            out.append(p._replace(name=name, setting=",".join(sel)))
    return tuple(out)
