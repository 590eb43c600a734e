"""Report part for context=inferred rows (infer.jsonl): inference error and scores.

Writes into the report's folder: ``inference.md`` / ``inference.json`` (expert-normalised
IQMs of each context-reading method with the context inferred beside the same agents
with it given and beside hidden; the estimate error per dimension, normalised and
physical, by region and by observed steps), ``infer_error_<env>_<obs>_<setting>.png``
(error at the end of the episode against the true context, training range marked) and
``infer_steps_<env>_<obs>_<setting>.png`` (error against the number of observed steps).
"""

from __future__ import annotations

import json
import os
import warnings

import numpy as np

from mjx_dreamer.analysis import intervals as iv
from mjx_dreamer.analysis import scoring as sc
from mjx_dreamer.run.files import read_jsonl

INFER_FILE = "infer.jsonl"
SHOWN = ("crssm", "concat")  # methods that can infer, in table order


def _save(fig, out_dir: str, name: str) -> None:
    """Lay out, write out_dir/name as a PNG at 90 dpi and close the figure."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(os.path.join(out_dir, name), dpi=90)
    plt.close(fig)


def split_rows(rows: list[dict]) -> tuple[list[dict], list[dict]]:
    """(given-context rows, inferred-context rows) by their context_source marker."""
    given = [r for r in rows if r.get("context_source", "given") == "given"]
    return given, [r for r in rows if r.get("context_source") == "inferred"]


def find_rows(paths: list[str]) -> tuple[list[dict], list[str]]:
    """infer.jsonl rows under the run dirs among `paths` (searched recursively); a
    kept results folder's infer.jsonl.gz where a folder has no plain one."""
    files = []
    for p in paths:
        if os.path.isdir(p):
            for root, _, names in sorted(os.walk(p)):
                for n in (INFER_FILE, INFER_FILE + ".gz"):
                    if n in names:
                        files.append(os.path.join(root, n))
                        break
    return [r for f in files for r in read_jsonl(f)], files


def _arr(x) -> np.ndarray:
    """Nested lists with None -> float array with NaN."""
    return np.array(
        [np.nan if v is None else v for v in np.ravel(np.array(x, object))], np.float64
    ).reshape(np.shape(np.array(x, object)))


def _fmt(v) -> str:
    return "n/a" if v is None else f"{v[0]:.3f} [{v[1]:.3f}, {v[2]:.3f}]"


def _scores(inferred, given, space, setting, experts, tie, policy, reps, seed):
    """{(label, region): (IQM, lo, hi, seeds)} for inferred / given / hidden agents.

    A method's given-context rows are cut to the seeds it was inferred with, so that
    both rows score the same agents (inference may have run on some programs only).
    """
    groups = {}
    for m in SHOWN:
        groups[f"{m} inferred"] = (inferred, m)
        seeds = {
            r["seed"] for r in inferred if (r["mode"], r["setting"]) == (m, setting)
        }
        same = [r for r in given if r.get("mode") != m or r.get("seed") in seeds]
        groups[f"{m} given"] = (same, m)
    groups["hidden"] = (given, "hidden")
    out = {}
    for label, (rows, m) in groups.items():
        c = sc.score_matrix(rows, space, setting, m, experts, tie, policy)
        if c is None or (label.endswith("given") and not _has(inferred, m, setting)):
            continue
        for region in sc.REGIONS:
            x = c.region_scores(region)
            if x.size:
                out[(label, region)] = (*iv.iqm_ci({"x": x}, reps, seed)["x"], len(x))
    return out


def _seeds(cells: dict, label: str, regions: list[str]) -> int:
    """The number of agents (seeds) behind a row of the scores table."""
    return max(cells[(label, g)][3] for g in regions if (label, g) in cells)


def _has(rows, mode, setting) -> bool:
    return any(r.get("mode") == mode and r.get("setting") == setting for r in rows)


def _errors(rows, space, setting):
    """Per region: {dim: (mean abs error at the end, normalised, physical)} and by steps."""
    regions = space.regions(setting)
    grid = sc.snap(space.grid()[0])
    lookup = {tuple(g): i for i, g in enumerate(grid)}
    by_region: dict[str, list[dict]] = {}
    for r in rows:
        g = lookup.get(tuple(sc.snap(r["context"])))
        if g is not None and regions[g] is not None:
            by_region.setdefault(regions[g], []).append(r)
    out = {}
    for region, rs in by_region.items():
        end_n = np.stack([_arr(r["error_end_norm"]) for r in rs])  # [R, C]
        end_p = np.stack([_arr(r["error_end"]) for r in rs])
        at_n = np.stack([_arr(r["error_norm"]) for r in rs])  # [R, S, C]
        with warnings.catch_warnings():  # a step count no episode reached stays NaN
            warnings.simplefilter("ignore", RuntimeWarning)
            at = np.nanmean(at_n, 0).tolist()
        out[region] = dict(
            rows=len(rs),
            end_norm=np.nanmean(end_n, 0).tolist(),
            end=np.nanmean(end_p, 0).tolist(),
            steps=rs[0]["estimate_steps"],
            at_norm=at,
        )
    return out


def write(out_dir, inferred, given, spaces, experts, tie, policy, reps, seed) -> dict:
    """Tables and plots of the inferred rows; returns the summary also put in JSON."""
    summary = []
    md = [
        "# Context inferred by the world model",
        "",
        "Expert-normalised IQM [95% stratified-bootstrap CI] over seeds x contexts of the "
        "same agents with the context inferred (context=inferred) and given (its seeds "
        "cut to those inferred), and of hidden-context agents; error = mean |estimate - "
        "true| after the episode's last observed step, over episodes and contexts of the "
        "region.",
        "",
    ]
    groups = sorted({(r["env"], r["obs"], r["setting"]) for r in inferred})
    for env, obs, setting in groups:
        space = spaces[env]
        mine = [r for r in inferred if (r["env"], r["obs"]) == (env, obs)]
        theirs = [r for r in given if (r.get("env"), r.get("obs")) == (env, obs)]
        ex = experts.get(env)
        ex = None if ex is None else (ex["keys"], ex["expert"], ex["random"])
        cells = _scores(mine, theirs, space, setting, ex, tie, policy, reps, seed)
        regions = [g for g in sc.REGIONS if any(k[1] == g for k in cells)]
        labels = list(dict.fromkeys(k[0] for k in cells))
        md += [f"## {env} {obs}, trained {setting}", ""]
        md += [
            "| method | seeds | " + " | ".join(regions) + " |",
            "|---|---|" + "---|" * len(regions),
        ]
        md += [
            f"| {lab} | {_seeds(cells, lab, regions)} | "
            + " | ".join(_fmt(cells.get((lab, g))) for g in regions)
            + " |"
            for lab in labels
        ]
        sel = [r for r in mine if r["setting"] == setting]
        for m in SHOWN:
            rows_m = [r for r in sel if r["mode"] == m]
            if not rows_m:
                continue
            err = _errors(rows_m, space, setting)
            dims = rows_m[0]["inferred_dims"]
            names = [space.names[d] for d in dims]
            md += ["", f"{m}: estimate error after the last observed step", ""]
            head = ["region", "rows"] + [f"{n} (norm.)" for n in names] + names
            md += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
            for g in sc.REGIONS:
                if g in err:
                    e = err[g]
                    vals = [e["end_norm"][d] for d in dims] + [
                        e["end"][d] for d in dims
                    ]
                    md.append(
                        f"| {g} | {e['rows']} | "
                        + " | ".join(f"{v:.3f}" for v in vals)
                        + " |"
                    )
            steps = next(iter(err.values()))["steps"]
            md += ["", f"{m}: normalised error after n observed steps", ""]
            head = ["region", "dim"] + [str(s) for s in steps]
            md += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
            for g in sc.REGIONS:
                for d, n in zip(dims, names, strict=True):
                    if g in err:
                        vals = [_cell(v[d]) for v in err[g]["at_norm"]]
                        md.append(f"| {g} | {n} | " + " | ".join(vals) + " |")
            summary.append(dict(env=env, obs=obs, setting=setting, mode=m, error=err))
            _plot(out_dir, env, obs, setting, m, rows_m, space, dims, err)
        summary.append(
            dict(
                env=env,
                obs=obs,
                setting=setting,
                scores={f"{k[0]}|{k[1]}": v for k, v in cells.items()},
            )
        )
        md.append("")
    with open(os.path.join(out_dir, "inference.md"), "w") as f:
        f.write("\n".join(md) + "\n")
    with open(os.path.join(out_dir, "inference.json"), "w") as f:
        json.dump(_clean(summary), f, indent=1)
    return {"groups": len(groups), "rows": len(inferred)}


def _cell(v) -> str:
    return "–" if v is None or not np.isfinite(v) else f"{v:.3f}"


def _clean(x):
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x


def _plot(out_dir, env, obs, setting, mode, rows, space, dims, err) -> None:
    """Error (physical) against the true value per inferred dim; error against steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(1, len(dims), figsize=(6 * len(dims), 4), squeeze=False)
    for ax, d in zip(axs[0], dims, strict=True):
        others = [i for i in range(space.dim) if i != d]
        on = [
            r
            for r in rows
            if all(np.isclose(r["context"][i], space.defaults[i]) for i in others)
        ]
        xs = sorted({r["context"][d] for r in on})
        for seed in sorted({r["seed"] for r in on}):
            ys = [
                next(
                    _arr(r["estimate_end"])[:, d]
                    for r in on
                    if r["seed"] == seed and r["context"][d] == x
                )
                for x in xs
            ]
            ax.errorbar(
                xs,
                [np.nanmean(y) for y in ys],
                yerr=[np.nanstd(y) for y in ys],
                fmt="o-",
                capsize=2,
                alpha=0.7,
                label=f"seed {seed}: mean +- sd over episodes",
            )
        ax.plot(xs, xs, "k--", label="true")
        ax.axvspan(
            space.train_lo[d],
            space.train_hi[d],
            color="grey",
            alpha=0.15,
            label="train range",
        )
        ax.set(
            xlabel=f"true {space.names[d]}",
            ylabel=f"estimated {space.names[d]}",
            title=f"{env} {obs} {mode}, trained {setting}: end of episode",
        )
        ax.legend(fontsize=7)
    _save(fig, out_dir, f"infer_error_{env}_{obs}_{setting}_{mode}.png")
    fig, ax = plt.subplots(figsize=(6, 4))
    for g, e in err.items():
        at = np.asarray(e["at_norm"], np.float64)
        for d in dims:
            ax.plot(e["steps"], at[:, d], "o-", label=f"{g}: {space.names[d]}")
    ax.set(
        xscale="log",
        xlabel="observed steps",
        ylabel="|estimate - true| (normalised)",
        title=f"{env} {obs} {mode}, trained {setting}",
    )
    ax.legend(fontsize=7)
    _save(fig, out_dir, f"infer_steps_{env}_{obs}_{setting}_{mode}.png")
