"""The paper's Table 1 and its 100k-step Walker appendix table, as cells to compare with."""

from __future__ import annotations

from mjx_dreamer.analysis import scoring as sc

ENVS, OBS = ("cartpole", "walker"), ("features", "pixels")

# The paper's Table 1: per row CP-feat, CP-pix, W-feat, W-pix x (I, E, I+E).
_PAPER = """
single_0 default 1 1 - 1 .938 - .903 .561 - .940 .546 -
single_0 hidden 1 1 - 1 .995 - .967 .764 - .945 .708 -
single_0 concat 1 1 - 1 .997 - .966 .769 - .966 .733 -
single_0 crssm 1 1 - 1 1 - .985 .806 - .959 .710 -
single_1 default 1 .995 - .677 .059 - .885 .479 - .959 .461 -
single_1 hidden 1 .996 - 1 .169 - .959 .571 - .947 .571 -
single_1 concat 1 .987 - 1 .210 - .926 .597 - .983 .635 -
single_1 crssm 1 1 - 1 .374 - .998 .674 - .994 .623 -
dual default 1 .945 .998 .901 .038 .210 .842 .520 .595 .915 .503 .570
dual hidden 1 .989 1 1 .149 .701 .966 .764 .843 .952 .666 .772
dual concat 1 .970 1 1 .257 .779 .972 .727 .830 .965 .724 .823
dual crssm 1 .997 1 1 .334 .826 .982 .677 .820 .988 .691 .843
"""
COLS = [(e, o) for e in ENVS for o in OBS]


def _paper_cells(text: str, cols: list[tuple[str, str]]) -> dict:
    """{(env, obs, setting, method, region): IQM, None for '-'} of a paper table's rows."""
    return {
        (*cols[j // 3], s, m, sc.REGIONS[j % 3]): (None if v == "-" else float(v))
        for s, m, *vals in (ln.split() for ln in text.strip().splitlines())
        for j, v in enumerate(vals)
    }


PAPER = _paper_cells(_PAPER, COLS)

# The paper's appendix table: Walker after 100k env steps, per row features, pixels x
# (I, E, I+E). Walker runs of at most WALKER_SHORT steps (the study's Walker block runs
# 100k) are compared with it, longer ones with Table 1 (500k).
_PAPER_WALKER_100K = """
single_0 default .737 .551 - .549 .376 -
single_0 hidden .682 .547 - .697 .489 -
single_0 concat .864 .684 - .656 .520 -
single_0 crssm .779 .661 - .565 .450 -
single_1 default .824 .406 - .634 .305 -
single_1 hidden .833 .437 - .674 .376 -
single_1 concat .741 .402 - .732 .409 -
single_1 crssm .947 .456 - .819 .391 -
dual default .749 .411 .537 .574 .326 .372
dual hidden .722 .401 .521 .649 .396 .469
dual concat .652 .357 .470 .658 .406 .494
dual crssm .884 .447 .632 .606 .333 .423
"""
PAPER_WALKER_100K = _paper_cells(_PAPER_WALKER_100K, [("walker", o) for o in OBS])
WALKER_SHORT = 300_000


def paper_reference(comps: dict) -> tuple[dict, str]:
    """The paper's cells matching the runs' Walker budget, and the table's title."""
    steps = [st for k, c in comps.items() if k[0] == "walker" for st in c.steps]
    if steps and max(steps) <= WALKER_SHORT:
        title = (
            "paper: 10 seeds, CartPole 50k steps / Walker 100k steps, appendix table"
        )
        return PAPER | PAPER_WALKER_100K, title
    return PAPER, "paper: 10 seeds, CartPole 50k / Walker 500k steps"
