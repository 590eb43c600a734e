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

from mjx_dreamer.analysis import infer_report, plots, tables
from mjx_dreamer.analysis import paper as P
from mjx_dreamer.analysis import scoring as sc

# Eval rows as evaluation writes them, or gzipped as results/ keeps them.
JSONL = (".jsonl", ".jsonl.gz")
EXPERT_MODES = ("measured", "max")  # trained experts, or the env's maximum return
RANDOM_MODES = ("all", "first")  # every input's random rows, or the first file's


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


def _max_expert_rows(env: str, space) -> list[dict]:
    """One pseudo expert row per expert context at the env's maximum return."""
    import envs

    top = float(envs.max_return(env))
    return [dict(context=list(map(float, e)), mean=top, seed=0) for e in space.experts]


def _experts(
    rows: list[dict],
    env: str,
    space,
    policy: str,
    notes: list[str],
    expert: str,
    random: str = "all",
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
    rnd = [r for r in mine if r.get("policy") == "random"]
    rnd = _random_set(rnd, env, notes, first=random == "first")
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
        miss = ", ".join(map(tables.ctx, sorted(missing)))
        notes.append(f"{env}: no expert runs for {miss} (next-nearest used)")
    for i in np.flatnonzero(er <= rr):
        msg = (
            f"{env}: WARNING expert {tables.ctx(keys[i])} returns {er[i]:.1f}, at or below "
            f"random ({rr[i]:.1f}): scores normalised by it are meaningless"
        )
        notes.append(msg)  # main() prints these on stderr too
    return keys, er, rr


def _random_set(
    rnd: list[dict], env: str, notes: list[str], first: bool = False
) -> list[dict]:
    """The random rows one env's baseline comes from, the same whichever runs are given
    with them: the rows of the most episodes (others left out, with a note); files whose
    rows of that count differ at one (context, seed) are refused (their evaluations
    differ, so no one baseline fits both), unless `first` keeps the first such file's."""
    if not rnd:
        return rnd
    count = lambda r: len(r.get("returns") or [r["mean"]])
    top = max(map(count, rnd))
    _drop(
        notes, [r for r in rnd if count(r) != top], f"random rows of < {top} episodes"
    )
    keep = [r for r in rnd if count(r) == top]
    if first:
        keep = _first_file(keep, env, notes)
    per_key: dict[tuple, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    for r in keep:
        k = (tuple(sc.snap(r["context"]).tolist()), r["seed"])
        per_key[k][r.get("_file", "?")].append(tuple(r.get("returns") or [r["mean"]]))
    for (ctx, seed), by_file in per_key.items():
        sets = {f: sorted(v) for f, v in by_file.items()}
        head, *others = sets
        for f in others:
            if sets[f] != sets[head]:
                raise ReportError(
                    f"{env}: the random baselines of {head} and {f} differ at context "
                    f"{tables.ctx(ctx)}, seed {seed} (the runs were evaluated differently): "
                    "report them apart, evaluate them again alike, or take the first "
                    "input's baseline with random=first"
                )
    return keep


def _first_file(rnd: list[dict], env: str, notes: list[str]) -> list[dict]:
    """random=first: the rows of the first input file among rnd; the other files' rows
    are left out (one note each). For runs whose random baselines are equally valid
    draws that differ in their bits (docs/study.md, "Reports over pieces")."""
    first = rnd[0].get("_file", "?")  # rows are read in the order the inputs are given
    _drop(notes, [r for r in rnd if r.get("_file", "?") != first], "random=first")
    notes.append(f"{env}: random baseline from {first} only (random=first)")
    return [r for r in rnd if r.get("_file", "?") == first]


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
        if r.get("env") not in P.ENVS:
            by_why[f"env {r.get('env')!r} is not one of {list(P.ENVS)}"].append(r)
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
    random: str = "all",
) -> dict:
    """eval.jsonl files / run dirs -> out_dir/{table.md, table.csv, scores.json, *.png}."""
    if expert not in EXPERT_MODES:
        raise ReportError(f"expert={expert!r}: choose {' or '.join(EXPERT_MODES)}")
    if random not in RANDOM_MODES:
        raise ReportError(f"random={random!r}: choose {' or '.join(RANDOM_MODES)}")
    rows, files = load_rows(eval_files)
    rows, inferred = infer_report.split_rows(rows)  # context=inferred rows apart
    more, infer_files = infer_report.find_rows(eval_files)
    inferred += more
    if not rows:
        raise ReportError(f"no evaluation rows in {', '.join(files) or 'the inputs'}")
    notes: list[str] = []
    read = len(rows)
    rows = _unscored(rows, policy, notes)
    present = [e for e in P.ENVS if any(r.get("env") == e for r in rows)]
    if spaces is None:
        import envs

        spaces = {e: envs.context_space(e) for e in present}
    comps, experts, raw = {}, {}, {}
    for env in present:
        ex = _experts(rows, env, spaces[env], policy, notes, expert, random)
        raw[env] = ex is None
        if ex is not None:
            experts[env] = dict(zip(("keys", "expert", "random"), ex, strict=True))
        for obs in P.OBS:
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
    meta["random"] = random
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
    tables.write_tables(out_dir, out, comps)
    plots.plot_returns(out_dir, comps, spaces, experts)
    plots.plot_aggregate(out_dir, out)
    if inferred:  # inference.md, inference.json, infer_*.png
        args = (out_dir, inferred, rows, spaces, experts, tie, policy, reps, seed)
        out["inferred"] = infer_report.write(*args) | {"files": infer_files}
    return out
