"""The report's markdown and CSV tables: table.md and table.csv (docs/method.md 10)."""

from __future__ import annotations

import os

import numpy as np

from mjx_dreamer.analysis import paper as P
from mjx_dreamer.analysis import scoring as sc


def _ci(v: dict | None, key: str = "iqm", lo: str = "lo", hi: str = "hi", star=False):
    """'point [lo, hi] {seed_lo, seed_hi}' with 3 decimals (n/a when missing); the
    seed-level part where v has the matching keys (lo "x_lo" -> "x_seed_lo")."""
    if v is None or not all(
        np.isfinite(v[k]) for k in (key, lo, hi) if isinstance(v.get(k), float)
    ):
        return "n/a"
    text = f"{v[key]:.3f}{'*' if star else ''} [{v[lo]:.3f}, {v[hi]:.3f}]"
    s_lo, s_hi = lo[:-2] + "seed_lo", hi[:-2] + "seed_hi"
    if s_lo in v:
        text += f" {{{v[s_lo]:.3f}, {v[s_hi]:.3f}}}"
    return text


def ctx(c) -> str:
    """A context [C] as '(g, l)'."""
    return "(" + ", ".join(f"{float(v):g}" for v in c) + ")"


def _md_table(header: list[str], body: list[list]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return lines + ["| " + " | ".join(map(str, r)) + " |" for r in body]


CELL_KEYS = ("env", "obs", "setting", "method", "region")
POI_KEYS = ("env", "obs", "setting", "region", "vs")


def write_tables(out_dir: str, out: dict, comps: dict) -> None:
    """table.md (ours, paper, POI, runs, aggregate, ties, notes) and table.csv."""
    import pandas as pd

    meta = out["meta"]
    cells = {tuple(c[k] for k in CELL_KEYS): c for c in out["cells"]}
    poi = {tuple(p[k] for k in POI_KEYS): p for p in out["poi"]}
    pairs = [(e, o) for e, o in P.COLS if any(k[:2] == (e, o) for k in comps)]
    cols = [(e, o, r) for e, o in pairs for r in sc.REGIONS]
    methods = [m for m in sc.METHODS if any(k[3] == m for k in comps)]
    rivals = [m for m in methods if m != "crssm"] if "crssm" in methods else []
    best = {}
    for (e, o, s, _, r), v in cells.items():
        best.setdefault((e, o, s, r), []).append(v["iqm"])

    def star(v, e, o, s, r):
        return (
            len(best[(e, o, s, r)]) > 1 and v["iqm"] >= max(best[(e, o, s, r)]) - 1e-9
        )

    def layout(labels, get):
        body = []
        for s in sc.COMPARISONS:
            for m in labels:
                body.append([s, m])
                for e, o, r in cols:
                    dash = s != "dual" and r == "I+E"
                    body[-1].append("–" if dash else get(e, o, s, m, r))
        return body

    def ours(e, o, s, m, r):
        v = cells.get((e, o, s, m, r))
        return _ci(v, star=v is not None and star(v, e, o, s, r))

    def per_poi(e, o, s, m, r):
        return _ci(poi.get((e, o, s, r, m)), "poi")

    def per_diff(e, o, s, m, r):
        return _ci(poi.get((e, o, s, r, m)), "diff", "diff_lo", "diff_hi")

    ref, ref_title = P.paper_reference(comps)

    def paper(*k):
        return "n/a" if ref[k] is None else f"{ref[k]:.3f}"

    csv = [{"setting": s, "method": m} for s in sc.COMPARISONS for m in methods]
    for rec in csv:
        for e, o, r in cols:
            v, col = cells.get((e, o, rec["setting"], rec["method"], r)), f"{e}-{o} {r}"
            for suffix, key in (
                *(("", "iqm"), (" lo", "lo"), (" hi", "hi")),
                *((" seed lo", "seed_lo"), (" seed hi", "seed_hi")),
            ):
                rec[col + suffix] = None if v is None else v[key]
    pd.DataFrame(csv).to_csv(os.path.join(out_dir, "table.csv"), index=False)
    head = ["setting", "method"] + [f"{e}-{o} {r}" for e, o, r in cols]
    raw = [e for e, v in meta["raw"].items() if v]
    kind = "expert-normalised scores (not clipped)"
    if raw:
        kind += f"; RAW per-seed mean returns for {', '.join(raw)} (no expert rows)"
    md = [
        "# Zero-shot evaluation report",
        "",
        f"IQM of {kind}. Intervals: 95% percentile bootstrap, {meta['reps']} "
        f"replicates, bootstrap seed {meta['seed']} per cell; `[lo, hi]` stratified "
        "(rliable, the paper's: seeds resampled within each context), `{lo, hi}` "
        "seed-level (each seed resampled whole, with all its contexts' scores, as "
        "one agent produced them; docs/method.md 10.6). "
        f"Policy `{meta['policy']}`; nearest-expert "
        f"ties -> `{meta['tie']}` expert in the fixed order of docs/method.md 10.5. "
        f"Aggregate drop_seed_index: {meta['drop_seed_index']} (authors' like-for-like "
        "quirk when set). `*` = best IQM in the column within a setting. "
        f"{meta['rows']} rows from {len(meta['files'])} files.",
        "",
        "## Table 1 (ours)",
        "",
        *_md_table(head, layout(methods, ours)),
        "",
        f"## Table 1 ({ref_title})",
        "",
        *_md_table(head, layout(methods, paper)),
        "",
        "## P(cRSSM > Y) [95% CI] per setting (both cut to the smaller run count)",
        "",
        *_md_table(["setting", "Y"] + head[2:], layout(rivals, per_poi)),
        "",
        "## IQM(cRSSM) - IQM(Y) [95% CI] per setting (the same runs as the POI)",
        "",
        *_md_table(["setting", "Y"] + head[2:], layout(rivals, per_diff)),
        "",
        "## Aggregate over envs x settings (paper Fig. 3)",
        "",
    ]
    body = [
        [a["obs"], a["region"], a["method"], _ci(a), _ci(a, "og", "og_lo", "og_hi")]
        + [f"{a['runs']}x{a['contexts']}"]
        for a in out["aggregate"]
    ]
    head = ["obs", "region", "method", "IQM", "optimality gap", "runs x contexts"]
    md += _md_table(head, body) + ["", "## Aggregate P(cRSSM > Y) [95% CI]", ""]
    body = [
        [p["obs"], p["region"], p["vs"], _ci(p, "poi")]
        + [_ci(p, "diff", "diff_lo", "diff_hi")]
        for p in out["aggregate_poi"]
    ]
    md += _md_table(["obs", "region", "Y", "POI", "IQM(cRSSM) - IQM(Y)"], body)
    md += ["", "## Runs per (env, obs, setting, method)", ""]
    body = [
        [*k, ",".join(map(str, c.seeds)), ",".join(map(str, sorted(set(c.steps))))]
        + [",".join(map(str, c.dropped_seeds))]
        for k, c in comps.items()
    ]
    head = ["env", "obs", "setting", "method", "seeds", "steps", "dropped seeds"]
    md += _md_table(head, body) + ["", "## Nearest-expert ties", ""]
    seen = set()
    for (e, _, s, _), c in comps.items():
        if not c.ties or (e, s) in seen:
            continue
        seen.add((e, s))
        keys, pos = out["experts"][e]["keys"], list(c.grid_index)
        pick = 0 if meta["tie"] == "first" else -1
        items = [
            f"{ctx(c.contexts[pos.index(g)])} -> {ctx(keys[cand[pick]])} "
            f"(tied: {', '.join(ctx(keys[i]) for i in cand)})"
            for g, cand in c.ties
        ]
        md.append(f"* {e} {s}: " + "; ".join(items))
    md += ["", "## Notes", ""] + [f"* {n}" for n in out["notes"] or ["none"]]
    with open(os.path.join(out_dir, "table.md"), "w") as f:
        f.write("\n".join(md) + "\n")
