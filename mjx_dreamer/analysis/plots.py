"""The report's figures: returns along each swept axis (Fig. 2) and the aggregate (Fig. 3)."""

from __future__ import annotations

import os

import numpy as np

from mjx_dreamer.analysis import scoring as sc

NAMES = {"default": "Default", "hidden": "Hidden", "concat": "Concat", "crssm": "cRSSM"}
COLORS = {"default": "C0", "hidden": "C1", "concat": "C2", "crssm": "C3"}
REGION_LABEL = {
    "I": "Interpolation",
    "E": "Extrapolation",
    "I+E": "Inter+Extrapolation",
}
SE_LABEL = "shading: mean ± 1 SE over seeds"


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _outside_legend(fig, axes) -> None:
    """One legend for all panels, right of them, so it never covers data."""
    seen: dict[str, object] = {}
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            seen.setdefault(lab, h)
    fig.tight_layout(rect=(0, 0, 0.78, 1))
    fig.legend(
        list(seen.values()),
        list(seen),
        loc="center left",
        bbox_to_anchor=(0.79, 0.5),
        fontsize=7,
        frameon=False,
    )


def returns_figure(env: str, obs: str, s: str, comps: dict, space, experts: dict):
    """Mean +- 1 SE over seeds of the per-seed mean returns along each swept axis."""
    plt = _pyplot()
    grid, changed = space.grid()
    dims = [0, 1] if s == "dual" else [int(s[-1])]
    fig, axs = plt.subplots(1, len(dims), figsize=(4.5 * len(dims) + 2.5, 4))
    axs = np.atleast_1d(axs)
    for ax, d in zip(axs, dims, strict=True):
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
            ax.plot(x, mu, "o-", color=COLORS[m], label=f"{NAMES[m]} ({len(r)} seeds)")
            ax.fill_between(x, mu - se, mu + se, color=COLORS[m], alpha=0.2)
            if ref is None and not c.raw:
                ref = (x, c.nearest[cols])
        if ref is not None:
            (x, idx), ex = ref, experts[env]
            ax.step(x, ex["expert"][idx], "k--", where="mid", label="nearest expert")
            ax.step(x, ex["random"][idx], "k:", where="mid", label="random (nearest)")
            other = np.arange(space.dim) != d
            on = np.all(ex["keys"][:, other] == sc.snap(space.defaults)[other], 1)
            ax.plot(ex["keys"][on, d], ex["expert"][on], "k^", label="expert context")
        lo, hi = space.train_lo[d], space.train_hi[d]
        ax.axvspan(lo, hi, color="grey", alpha=0.12, label="training range")
        ax.set(xlabel=space.names[d], ylabel="episode return")
        ax.set_title(f"{env} {obs}, trained {s}", fontsize=9)
    # A proxy entry: the bands of every method are this one statistic.
    axs[0].plot([], [], color="grey", alpha=0.35, lw=6, label=SE_LABEL)
    _outside_legend(fig, axs)
    return fig


def plot_returns(out_dir: str, comps: dict, spaces: dict, experts: dict) -> None:
    """returns_<env>_<obs>_<setting>.png for every scored (env, obs, setting)."""
    plt = _pyplot()
    for env, obs, s in dict.fromkeys(k[:3] for k in comps):
        fig = returns_figure(env, obs, s, comps, spaces[env], experts)
        fig.savefig(os.path.join(out_dir, f"returns_{env}_{obs}_{s}.png"), dpi=90)
        plt.close(fig)


def _interval_panel(ax, items, key, lo, hi, names) -> None:
    for y, (a, m) in enumerate(zip(items, names, strict=True)):
        ax.hlines(y, a[lo], a[hi], color=COLORS[m], lw=10, alpha=0.7)
        ax.vlines(a[key], y - 0.3, y + 0.3, color="k")
    ax.set_yticks(range(len(items)), [NAMES[m] for m in names])
    ax.margins(x=0.15, y=0.2)


def aggregate_figure(recs: list[dict], raw: bool = False):
    """rliable-style aggregate: IQM and optimality gap with 95% CIs, a row per (obs, region)."""
    plt = _pyplot()
    rows = [(o, r) for o in ("features", "pixels") for r in sc.REGIONS]
    rows = [k for k in rows if any((a["obs"], a["region"]) == k for a in recs)]
    size = (10, 0.9 + 1.6 * len(rows))
    fig, axs = plt.subplots(len(rows), 2, figsize=size, layout="constrained")
    axs = np.atleast_2d(axs)
    score = "raw return" if raw else "expert-normalised"
    for i, (o, r) in enumerate(rows):
        items = [a for a in recs if (a["obs"], a["region"]) == (o, r)]
        ms = [a["method"] for a in items]
        for j, (key, lo, hi) in enumerate(
            (("iqm", "lo", "hi"), ("og", "og_lo", "og_hi"))
        ):
            ax = axs[i, j]
            _interval_panel(ax, items, key, lo, hi, ms)
            if not raw:  # 0 = the random policy, 1 = the expert
                for v in (0.0, 1.0):
                    ax.axvline(v, color="grey", ls="--", lw=0.8)
            ax.set_title(f"{o}: {REGION_LABEL[r]}", fontsize=9)
            ax.set_xlabel(f"{score} IQM" if j == 0 else f"optimality gap ({score})")
    fig.suptitle(
        f"Aggregate over envs x settings: IQM and optimality gap of {score} scores\n"
        "95% stratified-bootstrap CIs"
        + ("" if raw else "; dashed lines: 0 = random, 1 = expert"),
        fontsize=10,
    )
    return fig


def poi_figure(recs: list[dict]):
    """P(cRSSM > Y) with 95% CIs, a panel per (obs, region)."""
    plt = _pyplot()
    obs = [o for o in ("features", "pixels") if any(a["obs"] == o for a in recs)]
    size = (12, 1.2 + 1.8 * len(obs))
    fig, axs = plt.subplots(len(obs), 3, figsize=size, layout="constrained")
    axs = np.atleast_2d(axs)
    for i, o in enumerate(obs):
        for j, r in enumerate(sc.REGIONS):
            ax = axs[i, j]
            items = [a for a in recs if (a["obs"], a["region"]) == (o, r)]
            _interval_panel(ax, items, "poi", "lo", "hi", [a["vs"] for a in items])
            ax.axvline(0.5, color="r", ls="--")
            ax.set_title(f"{o}: {REGION_LABEL[r]}", fontsize=9)
            ax.set_xlabel("P(cRSSM > Y)")
    fig.suptitle("Probability of improvement of cRSSM over each method (95% CIs)")
    return fig


def plot_aggregate(out_dir: str, out: dict) -> None:
    """aggregate_iqm.png (Fig. 3 with the optimality gap) and poi.png."""
    plt = _pyplot()
    raw = bool(out["meta"]["raw"]) and all(out["meta"]["raw"].values())
    if out["aggregate"]:
        fig = aggregate_figure(out["aggregate"], raw)
        fig.savefig(os.path.join(out_dir, "aggregate_iqm.png"), dpi=90)
        plt.close(fig)
    if out["aggregate_poi"]:
        fig = poi_figure(out["aggregate_poi"])
        fig.savefig(os.path.join(out_dir, "poi.png"), dpi=90)
        plt.close(fig)
