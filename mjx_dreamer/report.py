"""Paper-style report from eval.jsonl files: Table 1, Fig. 2/3 plots, POI (benchmark.md 8-12).

python -m mjx_dreamer.report <eval.jsonl | run dir ...> out=<dir> [reps=2000 seed=0
    tie=first|last drop_seed=none|8 policy=sampled|deterministic expert=measured|max]

expert=max scores against the env's maximum return (its episode length: CartPole 500,
Walker 1000) at every expert context instead of trained experts; the paper's CartPole
experts reach 500 in every expert context (benchmark.md 12), so for CartPole this is
the paper's normalisation without training 21 experts. Random baselines stay measured.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import warnings

import numpy as np

from mjx_dreamer import report_infer
from mjx_dreamer import scoring as sc

ENVS, OBS = ("cartpole", "walker"), ("features", "pixels")
EXPERT_MODES = ("measured", "max")  # trained experts, or the env's maximum return
NAMES = {"default": "Default", "hidden": "Hidden", "concat": "Concat", "crssm": "cRSSM"}
COLORS = {"default": "C0", "hidden": "C1", "concat": "C2", "crssm": "C3"}
REGION_LABEL = {
    "I": "Interpolation",
    "E": "Extrapolation",
    "I+E": "Inter+Extrapolation",
}
# Paper Table 1 (benchmark.md 12.1): per row CP-feat, CP-pix, W-feat, W-pix x (I, E, I+E).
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
PAPER = {
    (*_COLS[j // 3], s, m, sc.REGIONS[j % 3]): (None if v == "-" else float(v))
    for s, m, *vals in (ln.split() for ln in _PAPER.strip().splitlines())
    for j, v in enumerate(vals)
}


def load_rows(paths: list[str]) -> tuple[list[dict], list[str]]:
    """Rows of eval*.jsonl files or run dirs (searched recursively), and the files read."""
    files = []
    for p in paths:
        if not os.path.isdir(p):
            files.append(p)
            continue
        for root, _, names in sorted(os.walk(p)):
            names = [n for n in sorted(names) if n.startswith("eval")]
            files += [os.path.join(root, n) for n in names if n.endswith(".jsonl")]
    rows = []
    for f in files:
        with open(f) as fh:
            rows += [json.loads(ln) for ln in fh if ln.strip()]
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
    """'point [lo, hi]' with 3 decimals (n/a when missing)."""
    if v is None:
        return "n/a"
    return f"{v[key]:.3f}{'*' if star else ''} [{v[lo]:.3f}, {v[hi]:.3f}]"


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
        ex = [r for r in ex if r.get("obs") == "features"] or ex
    # Random rows come with every run: use the expert seeds (9.1: 5 seeds), features.
    rnd = [r for r in mine if r.get("policy") == "random"]
    rnd = [r for r in rnd if r.get("obs") == "features"] or rnd
    rnd = [r for r in rnd if r["seed"] in {e["seed"] for e in ex}] or rnd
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
    return keys, er, rr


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
        raise ValueError(f"expert={expert!r}: choose {' or '.join(EXPERT_MODES)}")
    rows, files = load_rows(eval_files)
    rows, inferred = report_infer.split_rows(rows)  # context=inferred rows apart
    more, infer_files = report_infer.find_rows(eval_files)
    inferred += more
    os.makedirs(out_dir, exist_ok=True)
    notes: list[str] = []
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
    meta = dict(
        files=files, rows=len(rows), reps=reps, seed=seed, tie=tie, expert=expert
    )
    meta |= dict(policy=policy, drop_seed_index=drop_seed_index, raw=raw)
    meta["ci"] = "stratified bootstrap 95% percentile interval (rliable)"
    out = dict(meta=meta, notes=notes, experts=experts)
    out |= sc.summarize(comps, reps, seed, drop_seed_index)
    out["comparisons"] = [
        dict(zip(("env", "obs"), k, strict=False)) | dataclasses.asdict(c)
        for k, c in comps.items()
    ]
    with open(os.path.join(out_dir, "scores.json"), "w") as f:
        json.dump(_js(out), f, indent=1)
    _write_tables(out_dir, out, comps)
    _plot_returns(out_dir, comps, spaces, experts)
    _plot_aggregate(out_dir, out)
    if inferred:  # inference.md, inference.json, infer_*.png
        args = (out_dir, inferred, rows, spaces, experts, tie, policy, reps, seed)
        out["inferred"] = report_infer.write(*args) | {"files": infer_files}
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

    def paper(*k):
        return "n/a" if PAPER[k] is None else f"{PAPER[k]:.3f}"

    csv = [{"setting": s, "method": m} for s in sc.COMPARISONS for m in methods]
    for rec in csv:
        for e, o, r in cols:
            v, col = cells.get((e, o, rec["setting"], rec["method"], r)), f"{e}-{o} {r}"
            for suffix, key in (("", "iqm"), (" lo", "lo"), (" hi", "hi")):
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
        f"IQM of {kind}. CI: {meta['ci']}, {meta['reps']} replicates, bootstrap "
        f"seed {meta['seed']} per cell. Policy `{meta['policy']}`; nearest-expert "
        f"ties -> `{meta['tie']}` expert in the fixed benchmark.md 9.2 order. "
        f"Aggregate drop_seed_index: {meta['drop_seed_index']} (authors' like-for-like "
        "quirk when set). `*` = best IQM in the column within a setting. "
        f"{meta['rows']} rows from {len(meta['files'])} files.",
        "",
        "## Table 1 (ours)",
        "",
        *_md_table(head, layout(methods, ours)),
        "",
        "## Table 1 (paper: 10 seeds, CartPole 50k / Walker 500k steps)",
        "",
        *_md_table(head, layout(methods, paper)),
        "",
        "## P(cRSSM > Y) [95% CI] per setting (both cut to the smaller run count)",
        "",
        *_md_table(["setting", "Y"] + head[2:], layout(rivals, per_poi)),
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
        [p["obs"], p["region"], p["vs"], _ci(p, "poi")] for p in out["aggregate_poi"]
    ]
    md += _md_table(["obs", "region", "Y", "POI"], body)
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


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _plot_returns(out_dir: str, comps: dict, spaces: dict, experts: dict) -> None:
    """Fig. 2 style: mean +- SE over seeds of per-seed mean returns along each swept axis."""
    plt = _pyplot()
    for env, obs, s in dict.fromkeys(k[:3] for k in comps):
        space = spaces[env]
        grid, changed = space.grid()
        dims = [0, 1] if s == "dual" else [int(s[-1])]
        fig, axs = plt.subplots(1, len(dims), figsize=(6 * len(dims), 4), squeeze=False)
        for ax, d in zip(axs[0], dims, strict=True):
            pts = sorted(
                (i for i, ch in enumerate(changed) if ch in ((), (d,))),
                key=lambda i: grid[i, d],
            )
            ref = None
            for m in sc.METHODS:
                if (c := comps.get((env, obs, s, m))) is None:
                    continue
                pos = list(c.grid_index)
                cols = [pos.index(i) for i in pts if i in pos]
                x, r = c.contexts[cols, d], c.returns[:, cols]
                mu = r.mean(0)
                se = r.std(0, ddof=1) / np.sqrt(len(r)) if len(r) > 1 else 0 * mu
                label = f"{NAMES[m]} ({len(r)} seeds)"
                ax.plot(x, mu, "o-", color=COLORS[m], label=label)
                ax.fill_between(x, mu - se, mu + se, color=COLORS[m], alpha=0.2)
                if ref is None and not c.raw:
                    ref = (x, c.nearest[cols])
            if ref is not None:
                (x, idx), ex = ref, experts[env]
                ax.step(x, ex["expert"][idx], "k--", where="mid", label="expert")
                ax.step(x, ex["random"][idx], "k:", where="mid", label="random")
                other = np.arange(space.dim) != d
                on = np.all(ex["keys"][:, other] == sc.snap(space.defaults)[other], 1)
                ax.plot(ex["keys"][on, d], ex["expert"][on], "k^", label="expert ctx")
            lo, hi = space.train_lo[d], space.train_hi[d]
            ax.axvspan(lo, hi, color="grey", alpha=0.12, label="train range")
            title = f"{env} {obs}, trained {s}"
            ax.set(xlabel=space.names[d], ylabel="return", title=title)
            ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(os.path.join(out_dir, f"returns_{env}_{obs}_{s}.png"), dpi=90)
        plt.close(fig)


def _plot_aggregate(out_dir: str, out: dict) -> None:
    """aggregate_iqm.png (Fig. 3) and poi.png (P(cRSSM > Y)), rows obs x cols regions."""
    plt = _pyplot()
    jobs = [("aggregate_iqm", "iqm", out["aggregate"])]
    for name, key, recs in jobs + [("poi", "poi", out["aggregate_poi"])]:
        obs = [o for o in OBS if any(a["obs"] == o for a in recs)]
        if not obs:
            continue
        size = (12, 0.8 + 1.8 * len(obs))
        fig, axs = plt.subplots(len(obs), 3, figsize=size, squeeze=False)
        for i, o in enumerate(obs):
            for j, r in enumerate(sc.REGIONS):
                ax = axs[i, j]
                items = [a for a in recs if (a["obs"], a["region"]) == (o, r)]
                ms = [a.get("vs", a.get("method")) for a in items]
                for y, (a, m) in enumerate(zip(items, ms, strict=True)):
                    ax.hlines(y, a["lo"], a["hi"], color=COLORS[m], lw=10, alpha=0.7)
                    ax.vlines(a[key], y - 0.3, y + 0.3, color="k")
                ax.set_yticks(range(len(items)), [NAMES[m] for m in ms])
                ax.margins(x=0.15)
                if key == "poi":
                    ax.axvline(0.5, color="r", ls="--")
                ax.set_title(f"{o}: {REGION_LABEL[r]}", fontsize=9)
                ax.set_xlabel("IQM" if key == "iqm" else "P(cRSSM > Y)")
        fig.tight_layout()
        fig.savefig(os.path.join(out_dir, f"{name}.png"), dpi=90)
        plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """CLI: eval.jsonl files / run dirs, then key=value options (see module docstring)."""
    argv = sys.argv[1:] if argv is None else argv
    opts = dict(out="report", reps="2000", seed="0", tie="first", drop_seed="none")
    opts |= dict(policy="sampled", expert="measured")
    paths = []
    for a in argv:
        k, eq, v = a.partition("=")
        if eq and not os.path.exists(a):
            if k not in opts:
                raise SystemExit(f"unknown option {k!r}; options: {', '.join(opts)}")
            opts[k] = v
        else:
            paths.append(a)
    if not paths:
        raise SystemExit(__doc__)
    drop = None if opts["drop_seed"].lower() in ("none", "") else int(opts["drop_seed"])
    kw = dict(
        tie=opts["tie"],
        drop_seed_index=drop,
        policy=opts["policy"],
        expert=opts["expert"],
    )
    try:
        out = build_report(
            paths, opts["out"], int(opts["reps"]), int(opts["seed"]), **kw
        )
    except ValueError as e:  # a bad option value: one line, non-zero exit
        raise SystemExit(f"error: {e}") from None
    print(f"report: {opts['out']}/table.md ({len(out['cells'])} cells)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
