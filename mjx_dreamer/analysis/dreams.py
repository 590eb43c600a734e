"""Dreams of many worlds (paper Fig. 5, docs/method.md 8.3): render and measure them.

The programs that collect and imagine are loop/dream.py; this module draws the strips
and GIFs, measures the pole length in the frames and writes dreams.json.
"""

from __future__ import annotations

import json
import os

import jax
import numpy as np

from envs import render
from mjx_dreamer.agent.context import READS_CONTEXT
from mjx_dreamer.loop.dream import dream_batch
from mjx_dreamer.loop.dream_plan import Plan, make_plan
from mjx_dreamer.run import files

Array = jax.Array
POST, IMAG = (0, 170, 0), (220, 0, 0)  # border colours: posterior / imagined frames


def pole_length(frame: np.ndarray) -> float:
    """Pole half-length L of a CartPole frame [64, 64, 3] (40 px per L); nan if none."""
    # Only frames that look like the scene (white background) count as detectable.
    if np.median(frame) < 200:
        return float("nan")
    ext = render.pole_extent_px(frame)
    return ext / (2.0 * render.POLE_PX_PER_M) if ext > 0 else float("nan")


def to_uint8(image: np.ndarray) -> np.ndarray:
    """Decoder mean in [0, 1] -> uint8 frames."""
    return np.clip(np.round(np.asarray(image) * 255.0), 0, 255).astype(np.uint8)


def _cell(frame: np.ndarray, colour) -> np.ndarray:
    """Frame [64, 64, 3] with a 2 px border -> [68, 68, 3]."""
    cell = np.empty((68, 68, 3), np.uint8)
    cell[:] = colour
    cell[2:-2, 2:-2] = frame
    return cell


def column(true: np.ndarray, model: np.ndarray, cont: float, imagined: bool):
    """One step: truth / model / (model - truth + 1)/2 / end bar -> [210, 68, 3] u8."""
    diff = (model.astype(np.float32) - true.astype(np.float32)) / 255.0
    diff = np.round((diff + 1.0) * 0.5 * 255.0).astype(np.uint8)
    colour = IMAG if imagined else POST
    cells = [_cell(x, colour) for x in (true, model, diff)]
    # Predicted termination (continue head mode 0): a black bar, else light grey.
    bar = np.full((6, 68, 3), 0 if cont < 0.5 else 225, np.uint8)
    return np.concatenate(cells + [bar], 0)


def strip(true, model, cont, post_steps: int, length: int, columns: int) -> np.ndarray:
    """PNG strip of an episode: columns = all posterior + subsampled imagined steps."""
    from PIL import Image, ImageDraw

    post = list(range(min(post_steps, length)))
    n_imag = max(0, min(columns - len(post), length - len(post)))
    imag = np.unique(np.linspace(len(post), length - 1, n_imag).round().astype(int))
    steps = post + [int(t) for t in imag if t >= len(post)]
    cols = [column(true[t], model[t], cont[t], t >= post_steps) for t in steps]
    body = np.concatenate(cols, 1)
    img = Image.new("RGB", (body.shape[1] + 40, body.shape[0] + 12), "white")
    img.paste(Image.fromarray(body), (40, 12))
    draw = ImageDraw.Draw(img)
    for i, t in enumerate(steps):
        draw.text((40 + 68 * i + 2, 0), str(t), fill="black")
    for r, name in enumerate(("true", "model", "diff")):
        draw.text((2, 12 + 68 * r + 28), name, fill="black")
    return np.asarray(img)


def write_gif(path: str, true, model, cont, post_steps: int, length: int) -> None:
    """Animated GIF (pillow) of every step's column, 2x nearest upscaled."""
    from PIL import Image

    frames = []
    for t in range(length):
        col = column(true[t], model[t], cont[t], t >= post_steps)
        frames.append(Image.fromarray(col.repeat(2, 0).repeat(2, 1)))
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=100, loop=0)


def plot_obs(path: str, true, model, post_steps: int, length: int, title: str) -> None:
    """Featurized runs: true (solid) vs decoded (dashed) obs dims over time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dims = min(true.shape[-1], 8)
    fig, axes = plt.subplots(
        dims, 1, figsize=(8, 1.4 * dims), sharex=True, squeeze=False
    )
    for d, ax in enumerate(axes[:, 0]):
        ax.plot(true[:length, d], "k-", lw=1)
        ax.plot(model[:length, d], "r--", lw=1)
        ax.axvline(post_steps - 0.5, color="g")
        ax.set_ylabel(f"obs {d}")
    axes[0, 0].set_title(title)
    fig.savefig(path, dpi=80)
    plt.close(fig)


def _label(c, space) -> str:
    return "-".join(f"{n[0]}{v:g}" for n, v in zip(space.names, c, strict=True))


def _median(xs) -> float | None:
    xs = [x for x in xs if np.isfinite(x)]
    return float(np.median(xs)) if xs else None


def _inside(space, spec, c) -> bool:
    """Is c inside the agent's training range (its setting)?"""
    if spec.setting == "specific":
        return bool(np.allclose(c, spec.context, atol=1e-6))
    return bool(space.inside(spec.setting, np.asarray([c]))[0].all())


def _episode(env, rows, valid, dec, n: int, b: int, P: int, columns: int, stem: str):
    """Files and numbers of one dreamt episode (rows[n] collected, dec[b] dreamt)."""
    from PIL import Image

    length = int(valid[n].sum())
    post, imag = slice(0, min(P, length)), slice(P, length)
    cont = dec["cont"][b]
    res = {"length": length, "files": [os.path.basename(stem) + ".png"]}
    res["pred_termination"] = float(np.mean(cont[imag] < 0.5)) if length > P else None
    if env.pixels:
        true, model = rows.image[n], to_uint8(dec["image"][b])
        picture = strip(true, model, cont, P, length, columns)
        Image.fromarray(picture).save(stem + ".png")
        write_gif(stem + ".gif", true, model, cont, P, length)
        res["files"].append(os.path.basename(stem) + ".gif")
        err = np.abs(model / 255.0 - true / 255.0).mean((1, 2, 3))
    else:
        true, model = rows.obs[n], dec["obs"][b]
        plot_obs(stem + ".png", true, model, P, length, os.path.basename(stem))
        err = np.abs(model - true).mean(-1)
    res["error_post"] = float(err[post].mean()) if length else None
    res["error_imag"] = float(err[imag].mean()) if length > P else None
    if env.pixels and env.physics.name == "cartpole":
        res["L_true"] = [pole_length(x) for x in true[imag]]
        res["L_post"] = [pole_length(x) for x in model[post]]
        res["L_imag"] = [pole_length(x) for x in model[imag]]
    if "context" in dec and length > P:  # concat: the context the latent retained
        lo, hi = np.asarray(env.contexts.train_lo), np.asarray(env.contexts.train_hi)
        c = dec["context"][b][imag].mean(0)
        res["decoded_context"] = [float(v) for v in lo + (c + 1.0) * 0.5 * (hi - lo)]
    return res


def summarize(env, spec, plan: Plan, rows, valid, dec, columns: int, out: str):
    """Write every pair's files to out -> one result dict per pair (kind, L, errors)."""
    space, E, results = env.contexts, plan.episodes, []
    for i, (f, k) in enumerate(plan.pairs):
        fact, cond = plan.factual[f], plan.conds[k]
        inside = _inside(space, spec, cond)
        kind = "factual" if inside else "extrapolated"
        kind = kind if np.allclose(fact, cond) else "counterfactual"
        name = f"fact-{_label(fact, space)}_cond-{_label(cond, space)}"
        stem = os.path.join(out, name)
        eps = []
        for e in range(E):
            args = (f * E + e, i * E + e, plan.post_steps, columns, f"{stem}_ep{e}")
            eps.append(_episode(env, rows, valid, dec, *args))
        errs = [np.nan if e["error_imag"] is None else e["error_imag"] for e in eps]
        res = {"factual": fact.tolist(), "conditioning": cond.tolist(), "kind": kind}
        res |= {"conditioning_inside": inside, "error_imag": _median(errs)}
        if "L_imag" in eps[0]:
            pool = {s: sum((e[f"L_{s}"] for e in eps), []) for s in ("true", "post")}
            pool["imag"] = sum((e["L_imag"] for e in eps), [])
            res["length"] = {s: _median(v) for s, v in pool.items()}
            res["length"]["detected"] = int(np.isfinite(pool["imag"]).sum())
            res["length"]["imagined"] = len(pool["imag"])
        results.append({**res, "episodes": eps})
    return results


def _fit(pairs: list[dict]) -> dict | None:
    """Least squares L_imag ~ a + b_cond L_cond + b_obs L_obs over CartPole pairs."""
    pts = [
        (p["factual"][1], p["conditioning"][1], p.get("length", {}).get("imag"))
        for p in pairs
    ]
    pts = [p for p in pts if p[2] is not None]
    X = np.asarray([[1.0, c, f] for f, c, _ in pts]).reshape(-1, 3)
    if np.linalg.matrix_rank(X) < 3:
        return None
    y = np.asarray([y for *_, y in pts])
    a, b_cond, b_obs = (float(v) for v in np.linalg.lstsq(X, y, rcond=None)[0])
    fit = {"intercept": a, "per_conditioning": b_cond, "per_observation": b_obs}
    return {**fit, "pairs": len(pts)}


def dream_run(
    run_dir: str, agent=0, out="", columns=24, seed=0, deterministic=None, **plan
) -> dict:
    """Dream every (factual, conditioning) pair x episode of one run's agent -> summary.

    ``plan``: make_plan's keys (contexts, counterfactual, dim, episodes, post_steps,
    steps). Writes PNG strips, GIFs (pixels) and dreams.json to ``out``.
    """
    from mjx_dreamer.run.agents import load_run

    if columns < 1:
        raise ValueError(f"columns must be >= 1, got {columns}")
    run = load_run(run_dir)
    cfg, env, specs, meta = run.cfg, run.env, run.specs, run.meta
    if not 0 <= agent < len(specs):
        raise ValueError(f"agent={agent} is out of range (the run has {len(specs)})")
    plan = make_plan(env.contexts, **plan)
    params = jax.tree.map(lambda x: x[agent], run.params)
    det = cfg.train.deterministic_eval if deterministic is None else deterministic
    key = jax.random.PRNGKey(seed)
    rows, valid, dec = dream_batch(env, run.agent, params, plan, key, det)
    out = out or os.path.join(run_dir, "dreams")
    os.makedirs(out, exist_ok=True)
    spec = specs[agent]
    pairs = summarize(env, spec, plan, rows, valid, dec, columns, out)
    summary = {"run_dir": run_dir, "env": cfg.env.name, "obs": cfg.env.obs}
    summary |= {"mode": cfg.mode, "setting": spec.setting, "seed": spec.seed}
    summary |= {"agent": agent, "checkpoint_step": int(meta["env_steps"]), "out": out}
    summary |= {k: getattr(plan, k) for k in ("episodes", "post_steps", "steps")}
    summary |= {"policy": "deterministic" if det else "sampled"}
    summary |= {"context_names": list(env.contexts.names)}
    summary |= {"context_used": cfg.mode in READS_CONTEXT}
    summary["action_shift"] = "o_t's step consumes a_{t-1} (the authors': a_t)"
    summary |= {"fit": _fit(pairs), "pairs": pairs}
    text = json.dumps(summary, indent=1).encode()
    files.atomic_write(os.path.join(out, "dreams.json"), text)
    return summary


def table(summaries: list[dict]) -> str:
    """Printable table: one row per (run, factual, conditioning) pair, then the fit."""
    f = lambda x: "-" if x is None else f"{x:.3f}"
    lab = lambda c: "/".join(f"{v:g}" for v in c)
    head = "mode|obs ctx|cond ctx|kind|L true|L post|L imag|det|err".split("|")
    fmt = "{:8s} {:>12s} {:>12s} {:15s} {:>7s} {:>7s} {:>7s} {:>7s} {:>6s}"
    lines = [fmt.format(*head)]
    for s in summaries:
        for p in s["pairs"]:
            L = p.get("length") or {}
            det = f"{L['detected']}/{L['imagined']}" if L else "-"
            cells = (s["mode"], lab(p["factual"]), lab(p["conditioning"]), p["kind"])
            cells += (f(L.get("true")), f(L.get("post")), f(L.get("imag")), det)
            lines.append(fmt.format(*cells, f(p["error_imag"])))
        if s.get("fit"):
            b = s["fit"]
            lines.append(
                f"{s['mode']:8s} fit: L_imag = {b['intercept']:.3f} + "
                f"{b['per_conditioning']:.3f} L_cond + {b['per_observation']:.3f} L_obs"
            )
    return "\n".join(lines)
