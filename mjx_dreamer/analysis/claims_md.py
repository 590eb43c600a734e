"""claims.md: the claims of claims.py as Markdown tables, with the rules they follow."""

from __future__ import annotations

import os

from mjx_dreamer.analysis import claims as cl
from mjx_dreamer.analysis import scoring as sc
from mjx_dreamer.analysis.claims import (
    MAD_SCALE,
    MEANAD_SCALE,
    MIN_SEEDS,
    NO_RUNS,
    OUTLIER_MADS,
    side,
)


def _interval(r: dict, key: str = "poi") -> str:
    return (
        f"{r[key]:.2f} [{r['lo']:.2f}, {r['hi']:.2f}] "
        f"{{{r['seed_lo']:.2f}, {r['seed_hi']:.2f}}}"
    )


def _iqm_cells(r: dict) -> list[str]:
    """The IQM difference and its verdict, marked where it opposes the POI's."""
    d = r["iqm_diff"]
    opposed = d["verdict"] != "too few seeds" and {
        side(r["lo"], r["hi"]),
        side(d["lo"], d["hi"], 0.0),
    } == {-1, 1}
    return [
        _interval(d, "diff"),
        d["verdict"] + (" (**opposes the POI**)" if opposed else ""),
    ]


def _table(head: list[str], body: list[list]) -> list[str]:
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    return lines + ["| " + " | ".join(map(str, b)) + " |" for b in body]


def _where(r: dict) -> str:
    return f"{r['env']}-{r['obs']} {r['setting']} {r['region']}"


HEADER = f"""# The paper's headline claims at this scale

P(X > Y): probability of improvement of method X over Y (rliable: per context the
Mann-Whitney statistic over pairs of seeds, averaged over contexts), both methods' seeds
cut to the smaller count. Two 95% percentile bootstrap intervals:

* `[lo, hi]` stratified (rliable's, as the paper): the seeds of each context resampled
  independently, as if each seed x context score were its own run;
* `{{lo, hi}}` seed-level: whole agents resampled, each with all its contexts' scores (a
  seed is one agent that produced every context's score).

Verdict: *holds* where both intervals lie above 1/2, *reversed* where both lie below;
*holds (stratified only)* / *reversed (stratified only)* where only the stratified one
does; *unresolved* otherwise; *too few seeds* below {MIN_SEEDS} seeds.

IQM(X) - IQM(Y): the difference of the two methods' IQMs over the same runs, with the
same two bootstraps and the same rule against 0. It can oppose the POI's verdict (marked
where the stratified intervals point opposite ways): X then wins fewer seed pairs per
context than Y but by larger margins, which the IQM weighs and P(X > Y) does not.

Outlier seeds: per method and (env-obs, setting, region), a seed whose mean score over
the region's contexts lies more than {OUTLIER_MADS:g} scaled MADs ({MAD_SCALE} x the median
absolute deviation) from the median of the method's per-seed means; where the MAD is 0,
{MEANAD_SCALE} x the mean absolute deviation stands in, and where that is 0 too no seed is
flagged. Each claim with a flagged seed is decided again without the flagged seeds of
either method (each keeps all its other seeds, not cut to the smaller count).
"""


def claims_markdown(rows: list[dict]) -> str:
    """claims.md: the rules, the claims table, per-seed means with outliers, the
    verdicts without outlier seeds, over all seeds where the seed counts differ and,
    with seed sets, per set and pooled."""
    body = [
        [r["claim"], f"{r['env']}-{r['obs']}", r["setting"], r["region"]]
        + [r["seeds"], _interval(r), r["verdict"], *_iqm_cells(r)]
        for r in rows
    ]
    head = ["claim", "env-obs", "setting", "region", "seeds"]
    head += ["P(X > Y) [stratified] {seed-level}", "verdict"]
    head += ["IQM(X) - IQM(Y) [stratified] {seed-level}", "IQM verdict"]
    lines = [HEADER, "## Claims", "", *_table(head, body)]
    lines += ["", "## Per-seed mean scores (outliers in bold)", ""]
    per_seed = {}
    for r in rows:
        for m, summ in ((r["x"], r.get("x_per_seed")), (r["y"], r.get("y_per_seed"))):
            key = (r["env"], r["obs"], _rank(sc.COMPARISONS, r["setting"]))
            key += (_rank(sc.REGIONS, r["region"]), _rank(sc.METHODS, m))
            per_seed[key] = (_where(r), m, summ)
    body = []
    for key in sorted(per_seed):
        where, m, summ = per_seed[key]
        if summ is None:
            continue
        means = [
            f"**{s}: {v:.3f}**" if s in summ["outliers"] else f"{s}: {v:.3f}"
            for s, v in zip(summ["seeds"], summ["means"], strict=True)
        ]
        body.append(
            [where, m, f"{summ['median']:.3f}", f"{summ['mad']:.3f}", ", ".join(means)]
        )
    lines += _table(["where", "method", "median", "scaled MAD", "seed: mean"], body)
    lines += ["", "## Without outlier seeds", ""]
    body = []
    for r in rows:
        w = r.get("without_outliers")
        if not w:
            continue
        gone = [f"{r[k]} {', '.join(map(str, w['removed'][k]))}" for k in ("x", "y")]
        gone = "; ".join(g for g, k in zip(gone, "xy", strict=True) if w["removed"][k])
        p = _interval(w) if "poi" in w else "n/a"
        body.append(
            [r["claim"], _where(r), gone, f"{w['x_seeds']} vs {w['y_seeds']}", p]
            + [w["verdict"], r["verdict"]]
        )
    head = ["claim", "where", "removed", "seeds (X vs Y)"]
    head += ["P(X > Y) [stratified] {seed-level}", "verdict", "with them"]
    lines += _table(head, body) if body else ["No seed is flagged."]
    lines += _all_seeds_section(rows)
    labels = list(dict.fromkeys(v["set"] for r in rows for v in r.get("sets") or []))
    if labels:
        lines += ["", "## Replication across seed sets", ""]
        lines += [
            "Each set's own verdict beside the pooled one (all sets' seeds); "
            "*replicated*: every set agrees with the pooled verdict, and it is "
            "*holds* or *reversed*.",
            "",
        ]
        body = []
        for r in rows:
            got = {v["set"]: v for v in r.get("sets") or []}
            cells = [_short(got.get(k, dict(verdict=NO_RUNS))) for k in labels]
            rep = (
                "n/a" if r["replicated"] is None else "yes" if r["replicated"] else "no"
            )
            body.append([r["claim"], _where(r), *cells, _short(r), rep])
        lines += _table(["claim", "where", *labels, "pooled", "replicated"], body)
    return "\n".join(lines) + "\n"


def _all_seeds_section(rows: list[dict]) -> list[str]:
    """Claims whose methods have unequal seed counts, over all seeds of both."""
    body = []
    for r in rows:
        if w := r.get("all_seeds"):
            body.append(
                [r["claim"], _where(r), f"{w['x_seeds']} vs {w['y_seeds']}"]
                + [_interval(w), w["verdict"], r["verdict"], *_iqm_cells(w)]
            )
    if not body:
        return []
    head = ["claim", "where", "seeds (X vs Y)", "P(X > Y) [stratified] {seed-level}"]
    head += ["verdict", "cut to the smaller count"]
    head += ["IQM(X) - IQM(Y) [stratified] {seed-level}", "IQM verdict"]
    intro = (
        "The claims above cut both methods to their first min(N, M) seeds; where the "
        "counts differ, which seeds the cut keeps can decide the verdict. The same "
        "claims over every seed of both:"
    )
    return ["", "## All seeds where the methods' seed counts differ", "", intro, ""] + (
        _table(head, body)
    )


def _rank(order: tuple, v) -> tuple:
    """Sort key: v's place in order, unknown values after (by name)."""
    return (order.index(v), "") if v in order else (len(order), str(v))


def _short(v: dict) -> str:
    """'verdict (POI, seeds)' of one set's comparison."""
    if "poi" not in v:
        return v["verdict"]
    return f"{v['verdict']} ({v['poi']:.2f}, {v['seeds']} seeds)"


def write(out_dir: str, scores: dict, reps: int = 2000, seed: int = 0) -> str:
    """<out_dir>/claims.md from a report's scores (per seed set too when it holds
    several) -> its path."""
    from mjx_dreamer.run import files

    sets = cl.split_sets(scores)
    rows = cl.claims(scores, reps, sets=sets if len(sets) > 1 else (), seed=seed)
    path = os.path.join(out_dir, "claims.md")
    files.atomic_write(path, claims_markdown(rows).encode())
    return path
