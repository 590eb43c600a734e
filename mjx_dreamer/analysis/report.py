"""Paper-style report from eval.jsonl files: Table 1, Fig. 2/3 plots, POI (docs/method.md 10).

python eval.py report <eval.jsonl | run dir ...> [key=value ...]  (mjx_dreamer/cli/report.py)

expert=max scores against the env's maximum return (its episode length: CartPole 500,
Walker 1000) at every expert context instead of trained experts; the paper's CartPole
experts reach 500 in every expert context (docs/method.md 10.5), so for CartPole this is
the paper's normalisation without training 21 experts. Random baselines stay measured.
"""

from __future__ import annotations

import dataclasses
import gzip
import json
import os
import warnings
from collections import defaultdict

import numpy as np

from mjx_dreamer.analysis import infer_report, plots
from mjx_dreamer.analysis import scoring as sc

ENVS, OBS = ("cartpole", "walker"), ("features", "pixels")

# Eval rows as evaluation writes them, or gzipped as results/ keeps them.
JSONL = (".jsonl", ".jsonl.gz")
EXPERT_MODES = ("measured", "max")  # trained experts, or the env's maximum return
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
_COLS = [(e, o) for e in ENVS for o in OBS]


def _paper_cells(text: str, cols: list[tuple[str, str]]) -> dict:
    """{(env, obs, setting, method, region): IQM, None for '-'} of a paper table's rows."""
    return {
        (*cols[j // 3], s, m, sc.REGIONS[j % 3]): (None if v == "-" else float(v))
        for s, m, *vals in (ln.split() for ln in text.strip().splitlines())
        for j, v in enumerate(vals)
    }


PAPER = _paper_cells(_PAPER, _COLS)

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


class ReportError(ValueError):
    """Input the report cannot score (printed as one line, exit status 2)."""


def load_rows(paths: list[str]) -> tuple[list[dict], list[str]]:
    """Rows of eval*.jsonl(.gz) files or run dirs (searched recursively), and the files read.

    Every row is tagged with its file (``_file``). Refuses missing paths, unreadable
    rows and run directories (those with a config.json) without an eval*.jsonl.
    """
    files, bare = [], []
    for p in paths:
        if not os.path.exists(p):
            raise ReportError(f"no such file or directory: {p}")
        if not os.path.isdir(p):
            files.append(p)
            continue
        found, before = [], len(bare)
        for root, _, names in sorted(os.walk(p)):
            evals = [n for n in sorted(names) if n.startswith("eval")]
            # A gzipped copy beside its plain file would count every row twice.
            evals = [n for n in evals if n.endswith(JSONL) and n[:-3] not in names]
            evals = [os.path.join(root, n) for n in evals]
            if "config.json" in names and not evals:
                bare.append(root)
            found += evals
        if not found and len(bare) == before:
            bare.append(p)
        files += found
    if bare:
        raise ReportError(
            f"no eval.jsonl in {', '.join(bare)}: run python eval.py <run dir> first"
        )
    rows = []
    for f in files:
        # results/ keeps eval rows gzipped: a report rebuilds from them as they are.
        opener = gzip.open if f.endswith(".gz") else open
        with opener(f, "rt") as fh:
            for i, ln in enumerate(fh, 1):
                if not ln.strip():
                    continue
                try:
                    r = json.loads(ln)
                    r["context"], r["seed"], r["mean"]  # noqa: B018 (required keys)
                except (json.JSONDecodeError, KeyError, TypeError) as e:
                    raise ReportError(
                        f"{f}:{i} is not an eval row ({type(e).__name__}: {e})"
                    ) from None
                rows.append(r | {"_file": f})
    return rows, files


def _js(x):
    """numpy / tuples / non-finite floats -> plain JSON values (NaN, inf -> null)."""
    if isinstance(x, dict):
        return {str(k): _js(v) for k, v in x.items()}
    if isinstance(x, (list, tuple, np.ndarray)):
        return [_js(v) for v in (x.tolist() if isinstance(x, np.ndarray) else x)]
    if isinstance(x, (float, np.floating)):
        return float(x) if np.isfinite(x) else None
    return x.item() if isinstance(x, np.generic) else x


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


def _max_expert_rows(env: str, space) -> list[dict]:
    """One pseudo expert row per expert context at the env's maximum return."""
    import envs

    top = float(envs.max_return(env))
    return [dict(context=list(map(float, e)), mean=top, seed=0) for e in space.experts]


def _experts(
    rows: list[dict], env: str, space, policy: str, notes: list[str], expert: str
):
    """(keys, expert, random) of one env (featurised experts preferred); None: none."""
    mine = [r for r in rows if r.get("env") == env]
    if expert == "max":
        ex = _max_expert_rows(env, space)
        notes.append(f"{env}: expert return = the maximum return {ex[0]['mean']:g}")
    else:
        ex = [r for r in mine if r.get("setting") == "specific"]
        ex = [r for r in ex if r.get("policy", "sampled") == policy]
        feat = [r for r in ex if r.get("obs") == "features"]
        if feat and len(feat) < len(ex):
            _drop(
                notes,
                [r for r in ex if r.get("obs") != "features"],
                "pixel experts not used (featurised experts are)",
            )
        ex = feat or ex
    # The random policy ignores observations: every random row of the env counts.
    rnd = _random_set([r for r in mine if r.get("policy") == "random"], env, notes)
    seeds = sc.random_seeds(rnd)
    _drop(
        notes,
        [r for r in rnd if r["seed"] not in seeds],
        f"random rows of seeds outside the baseline's {','.join(map(str, seeds))}",
    )
    if rnd and set(seeds) != set(sc.RANDOM_SEEDS):
        notes.append(
            f"{env}: random baseline from seeds {','.join(map(str, seeds))} only "
            f"(the baseline's seeds are {','.join(map(str, sc.RANDOM_SEEDS))})"
        )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        keys, er, rr = sc.expert_table(space, ex, rnd)
    notes += [f"{env}: {w.message}" for w in caught]
    if not len(keys):
        notes.append(f"{env}: no expert rows -> its cells are IQMs of RAW returns")
        return None
    missing = {tuple(sc.snap(e).tolist()) for e in space.experts}
    missing -= {tuple(k) for k in keys.tolist()}
    if missing:
        miss = ", ".join(map(_t, sorted(missing)))
        notes.append(f"{env}: no expert runs for {miss} (next-nearest used)")
    for i in np.flatnonzero(er <= rr):
        msg = (
            f"{env}: WARNING expert {_t(keys[i])} returns {er[i]:.1f}, at or below "
            f"random ({rr[i]:.1f}): scores normalised by it are meaningless"
        )
        notes.append(msg)  # main() prints these on stderr too
    return keys, er, rr


def _random_set(rnd: list[dict], env: str, notes: list[str]) -> list[dict]:
    """The random rows one env's baseline comes from, the same whichever runs are given
    with them: the rows of the most episodes (others left out, with a note); files whose
    rows of that count differ at one (context, seed) are refused (their evaluations
    differ, so no one baseline fits both)."""
    if not rnd:
        return rnd
    count = lambda r: len(r.get("returns") or [r["mean"]])
    top = max(map(count, rnd))
    _drop(
        notes, [r for r in rnd if count(r) != top], f"random rows of < {top} episodes"
    )
    keep = [r for r in rnd if count(r) == top]
    per_key: dict[tuple, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    for r in keep:
        k = (tuple(sc.snap(r["context"]).tolist()), r["seed"])
        per_key[k][r.get("_file", "?")].append(tuple(r.get("returns") or [r["mean"]]))
    for (ctx, seed), by_file in per_key.items():
        sets = {f: sorted(v) for f, v in by_file.items()}
        first, *others = sets
        for f in others:
            if sets[f] != sets[first]:
                raise ReportError(
                    f"{env}: the random baselines of {first} and {f} differ at context "
                    f"{_t(ctx)}, seed {seed} (the runs were evaluated differently): "
                    "report them apart, or evaluate them again alike"
                )
    return keep


def _drop(notes: list[str], rows: list[dict], why: str) -> None:
    """One note per (file, agent, checkpoint) group of rows left out of the scores."""
    groups: dict[tuple, int] = {}
    for r in rows:
        k = (r.get("_file", "?"), *(r.get(x) for x in ("env", "obs", "mode")))
        k += (r.get("setting"), r.get("seed"), r.get("checkpoint_step", 0))
        k += (r.get("policy", "sampled"),)
        groups[k] = groups.get(k, 0) + 1
    for (f, e, o, m, s, seed, t, pol), n in groups.items():
        notes.append(
            f"dropped {n} rows of {f} ({e} {o} {m} {s} seed {seed} checkpoint {t} "
            f"policy {pol}): {why}"
        )


def _unscored(rows: list[dict], policy: str, notes: list[str]) -> list[dict]:
    """Rows any comparison or baseline can use; notes name every other row."""
    keep, by_why = [], defaultdict(list)
    for r in rows:
        pol, m, s = r.get("policy", "sampled"), r.get("mode"), r.get("setting")
        if r.get("env") not in ENVS:
            by_why[f"env {r.get('env')!r} is not one of {list(ENVS)}"].append(r)
        elif pol == "random":
            keep.append(r)
        elif pol != policy:
            by_why[f"policy {pol} (the report scores policy={policy})"].append(r)
        elif s == "specific" or (
            m in sc.METHODS and (m == "default" or s in sc.COMPARISONS)
        ):
            keep.append(r)
        else:
            by_why[f"no comparison scores mode={m} setting={s}"].append(r)
    for why, rs in by_why.items():
        _drop(notes, rs, why)
    kept, dropped = sc.latest_rows([r for r in keep if r.get("policy") != "random"])
    for why in dict.fromkeys(w for _, w in dropped):
        _drop(notes, [r for r, w in dropped if w == why], why)
    return kept + [r for r in keep if r.get("policy") == "random"]


def build_report(
    eval_files: list[str],
    out_dir: str,
    reps: int = 2000,
    seed: int = 0,
    tie: str = "first",
    drop_seed_index: int | None = None,
    policy: str = "sampled",
    spaces: dict | None = None,
    expert: str = "measured",
) -> dict:
    """eval.jsonl files / run dirs -> out_dir/{table.md, table.csv, scores.json, *.png}."""
    if expert not in EXPERT_MODES:
        raise ReportError(f"expert={expert!r}: choose {' or '.join(EXPERT_MODES)}")
    rows, files = load_rows(eval_files)
    rows, inferred = infer_report.split_rows(rows)  # context=inferred rows apart
    more, infer_files = infer_report.find_rows(eval_files)
    inferred += more
    if not rows:
        raise ReportError(f"no evaluation rows in {', '.join(files) or 'the inputs'}")
    notes: list[str] = []
    read = len(rows)
    rows = _unscored(rows, policy, notes)
    present = [e for e in ENVS if any(r.get("env") == e for r in rows)]
    if spaces is None:
        import envs

        spaces = {e: envs.context_space(e) for e in present}
    comps, experts, raw = {}, {}, {}
    for env in present:
        ex = _experts(rows, env, spaces[env], policy, notes, expert)
        raw[env] = ex is None
        if ex is not None:
            experts[env] = dict(zip(("keys", "expert", "random"), ex, strict=True))
        for obs in OBS:
            sub = [r for r in rows if (r.get("env"), r.get("obs")) == (env, obs)]
            for s in sc.COMPARISONS:
                for m in sc.METHODS:
                    c = sc.score_matrix(sub, spaces[env], s, m, ex, tie, policy)
                    if c is None:
                        continue
                    comps[(env, obs, s, m)] = c
                    if c.dropped_seeds:
                        notes.append(f"{env}/{obs}/{s}/{m}: dropped {c.dropped_seeds}")
    if any(raw.values()) and not all(raw.values()):
        notes.append("aggregate leaves out envs without experts (raw returns)")
    if not comps:
        raise ReportError(
            f"nothing to score in {len(files)} files: no rows of a scored "
            f"(mode, setting) with policy={policy}"
        )
    meta = dict(files=files, rows=read, reps=reps, seed=seed, tie=tie, expert=expert)
    meta |= dict(policy=policy, drop_seed_index=drop_seed_index, raw=raw)
    meta["ci"] = "stratified bootstrap 95% percentile interval (rliable)"
    meta["seed_ci"] = "seed-level bootstrap 95% percentile interval (whole agents)"
    out = dict(meta=meta, notes=notes, experts=experts)
    # Scores of an expert at or below random are non-finite (flagged in the notes);
    # their cells print n/a instead of numpy's warnings and inf [nan, nan].
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        out |= sc.summarize(comps, reps, seed, drop_seed_index)
    for ex in experts.values():
        bad = ex["expert"] <= ex["random"]
        ex["at_or_below_random"] = [
            k for k, b in zip(ex["keys"].tolist(), bad, strict=True) if b
        ]
    os.makedirs(out_dir, exist_ok=True)
    out["comparisons"] = [
        dict(zip(("env", "obs"), k, strict=False)) | dataclasses.asdict(c)
        for k, c in comps.items()
    ]
    with open(os.path.join(out_dir, "scores.json"), "w") as f:
        json.dump(_js(out), f, indent=1)
    _write_tables(out_dir, out, comps)
    plots.plot_returns(out_dir, comps, spaces, experts)
    plots.plot_aggregate(out_dir, out)
    if inferred:  # inference.md, inference.json, infer_*.png
        args = (out_dir, inferred, rows, spaces, experts, tie, policy, reps, seed)
        out["inferred"] = infer_report.write(*args) | {"files": infer_files}
    return out


def _t(c) -> str:
    return "(" + ", ".join(f"{float(v):g}" for v in c) + ")"


def _md_table(header: list[str], body: list[list]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return lines + ["| " + " | ".join(map(str, r)) + " |" for r in body]


_CELL_KEYS = ("env", "obs", "setting", "method", "region")
_POI_KEYS = ("env", "obs", "setting", "region", "vs")


def _write_tables(out_dir: str, out: dict, comps: dict) -> None:
    """table.md (ours, paper, POI, runs, aggregate, ties, notes) and table.csv."""
    import pandas as pd

    meta = out["meta"]
    cells = {tuple(c[k] for k in _CELL_KEYS): c for c in out["cells"]}
    poi = {tuple(p[k] for k in _POI_KEYS): p for p in out["poi"]}
    pairs = [(e, o) for e, o in _COLS if any(k[:2] == (e, o) for k in comps)]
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

    ref, ref_title = paper_reference(comps)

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
            f"{_t(c.contexts[pos.index(g)])} -> {_t(keys[cand[pick]])} "
            f"(tied: {', '.join(_t(keys[i]) for i in cand)})"
            for g, cand in c.ties
        ]
        md.append(f"* {e} {s}: " + "; ".join(items))
    md += ["", "## Notes", ""] + [f"* {n}" for n in out["notes"] or ["none"]]
    with open(os.path.join(out_dir, "table.md"), "w") as f:
        f.write("\n".join(md) + "\n")
