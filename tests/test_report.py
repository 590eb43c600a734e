"""build_report on synthetic eval.jsonl files (numpy only, a few seconds)."""

import collections
import gzip
import json
import os
import shutil
import warnings

import numpy as np
import pandas as pd
import pytest
from test_scoring import SPACES

from mjx_dreamer.analysis import paper, report, scoring, tables
from mjx_dreamer.cli import report as report_cli

QUALITY = {"default": 0.6, "hidden": 0.8, "concat": 0.85, "crssm": 0.95}
TOP = {"cartpole": 500.0, "walker": 1000.0}


def _row(env, obs, mode, setting, seed, ctx, idx, mean, policy="sampled"):
    rets = [mean - 1.0, mean, mean + 1.0]
    return dict(
        env=env,
        obs=obs,
        mode=mode,
        setting=setting,
        seed=seed,
        context=[float(v) for v in ctx],
        context_index=idx,
        changed=[],
        returns=rets,
        lengths=[100] * 3,
        mean=mean,
        std=float(np.std(rets)),
        min=min(rets),
        max=max(rets),
        checkpoint_step=5000,
        policy=policy,
    )


def _value(env, ctx):
    space = SPACES[env]
    z = (np.asarray(ctx) - space.defaults) / (
        np.asarray(space.train_hi) - space.train_lo
    )
    return TOP[env] * float(np.exp(-0.5 * (z**2).sum()))


def _dump(f, *args, **kw):
    f.write(json.dumps(_row(*args, **kw)) + "\n")


EXPERT_SEEDS = (0, 42, 1337, 13, 71)


def _random_mean(context, seed) -> float:
    """The random policy's mean return at a context: the same in every file, as
    evaluation writes it (a seed outside the baseline's returns 100)."""
    del context
    return 20.0 if seed in EXPERT_SEEDS else 100.0


def write_runs(
    root,
    envs=("cartpole",),
    obs=("features", "pixels"),
    seeds=(0, 42, 3),
    methods=tuple(QUALITY),
    experts=True,
    settings=scoring.COMPARISONS,
):
    """Run dirs like eval_run.py writes: agent rows + random rows; expert runs."""
    rng = np.random.default_rng(0)
    for env in envs:
        grid, _ = SPACES[env].grid()
        uniq = list(dict.fromkeys(SPACES[env].experts))
        for o in obs:
            for m in methods:
                for s in ["default"] if m == "default" else settings:
                    for seed in seeds:
                        d = os.path.join(root, f"{env}_{o}_{m}_{s}", str(seed))
                        os.makedirs(d)
                        q = QUALITY[m] * (1 + rng.normal(0, 0.03))  # seed effect
                        with open(os.path.join(d, "eval.jsonl"), "w") as f:
                            for i, c in enumerate(grid):
                                mean = q * _value(env, c) + rng.normal(0, 5)
                                _dump(f, env, o, m, s, seed, c, i, mean)
                            # random rows of a non-expert seed must not be used
                            for c in uniq:
                                _dump(
                                    f,
                                    env,
                                    o,
                                    "random",
                                    "random",
                                    seed,
                                    c,
                                    -1,
                                    _random_mean(c, seed),
                                    "random",
                                )
        if not experts:
            continue
        os.makedirs(os.path.join(root, f"{env}_experts"))
        with open(os.path.join(root, f"{env}_experts", "eval.jsonl"), "w") as f:
            for c in uniq:
                for seed in EXPERT_SEEDS:
                    mean = _value(env, c) + rng.normal(0, 5)
                    _dump(f, env, "features", "hidden", "specific", seed, c, -1, mean)
                    rnd = _random_mean(c, seed)
                    _dump(
                        f,
                        env,
                        "features",
                        "random",
                        "random",
                        seed,
                        c,
                        -1,
                        rnd,
                        "random",
                    )


def _parse(cell):
    """'point [lo, hi] {seed_lo, seed_hi}' -> the five numbers."""
    point, ci = cell.replace("*", "").split(" [")
    ci, seed_ci = ci.split("] {")
    lo, hi = ci.split(", ")
    seed_lo, seed_hi = seed_ci.rstrip("}").split(", ")
    return tuple(map(float, (point, lo, hi, seed_lo, seed_hi)))


def _md_table(text, title):
    lines = text.split(f"## {title}\n\n", 1)[1].split("\n\n", 1)[0].splitlines()
    head = [h.strip() for h in lines[0].strip("|").split("|")]
    return head, [[c.strip() for c in ln.strip("|").split("|")] for ln in lines[2:]]


def test_build_report(tmp_path):
    runs, out = tmp_path / "runs", tmp_path / "out"
    write_runs(str(runs), envs=("cartpole", "walker"))
    files = [str(runs / f"{e}_experts" / "eval.jsonl") for e in ("cartpole", "walker")]
    res = report.build_report([str(runs)], str(out), reps=50, spaces=SPACES)
    assert set(files) <= set(res["meta"]["files"])
    names = set(os.listdir(out))
    assert {
        "table.md",
        "table.csv",
        "scores.json",
        "aggregate_iqm.png",
        "poi.png",
    } <= names
    for env in ("cartpole", "walker"):
        for o in ("features", "pixels"):
            for s in scoring.COMPARISONS:
                assert f"returns_{env}_{o}_{s}.png" in names
    scores = json.loads((out / "scores.json").read_text())
    cells = {tuple(c[k] for k in tables.CELL_KEYS): c for c in scores["cells"]}
    # Region sizes: the default agent is filtered like the setting it is compared with.
    counts = {"single_0": (5, 10), "single_1": (4, 10), "dual": (10, 36, 38)}
    for s, n in counts.items():
        for m in QUALITY:
            got = [
                cells[("cartpole", "pixels", s, m, r)]["contexts"]
                for r in scoring.REGIONS[: len(n)]
            ]
            assert tuple(got) == n
            assert ("cartpole", "pixels", s, m, "I+E") in cells or s != "dual"
    md = (out / "table.md").read_text()
    head, body = _md_table(md, "Table 1 (ours)")
    cols = [
        f"{e}-{o} {r}"
        for e in ("cartpole", "walker")
        for o in ("features", "pixels")
        for r in scoring.REGIONS
    ]
    assert head == ["setting", "method"] + cols
    assert [(r[0], r[1]) for r in body] == [
        (s, m) for s in scoring.COMPARISONS for m in QUALITY
    ]
    csv = pd.read_csv(out / "table.csv").to_dict("records")
    for row, crow in zip(body, csv, strict=True):
        s, m = row[:2]
        for col, cell in zip(cols, row[2:], strict=True):
            e, o, r = col.replace("-", " ").split()
            if s != "dual" and r == "I+E":
                assert cell == "–"
                continue
            c = cells[(e, o, s, m, r)]
            keys = ("iqm", "lo", "hi", "seed_lo", "seed_hi")
            assert _parse(cell) == tuple(round(c[k], 3) for k in keys)
            assert crow[col] == pytest.approx(c["iqm"])
            assert crow[col + " lo"] == pytest.approx(c["lo"])
            assert crow[col + " seed hi"] == pytest.approx(c["seed_hi"])
            assert c["lo"] <= c["iqm"] <= c["hi"]
            assert c["seed_lo"] <= c["iqm"] <= c["seed_hi"]
    # Every POI record carries both intervals and the IQM difference of its runs.
    assert "`{lo, hi}` seed-level" in md and "Policy `sampled`" in md
    for p in scores["poi"] + scores["aggregate_poi"]:
        assert p["seed_lo"] <= p["seed_hi"] and p["diff_lo"] <= p["diff_hi"]
        assert p["diff_seed_lo"] <= p["diff_seed_hi"]
    where = ("walker", "features", "dual", "E")
    poi = {tuple(p[k] for k in tables.POI_KEYS): p for p in scores["poi"]}
    p = poi[(*where, "default")]
    best, base = cells[(*where[:3], "crssm", "E")], cells[(*where[:3], "default", "E")]
    assert p["diff"] == pytest.approx(best["iqm"] - base["iqm"])  # 3 runs each
    title = "IQM(cRSSM) - IQM(Y) [95% CI] per setting (the same runs as the POI)"
    _, diffs = _md_table(md, title)
    row = next(r for r in diffs if r[:2] == ["dual", "default"])
    got = _parse(row[2 + cols.index("walker-features E")])
    keys = ("diff", "diff_lo", "diff_hi", "diff_seed_lo", "diff_seed_hi")
    assert got == tuple(round(p[k], 3) for k in keys)
    # Synthetic ordering: cRSSM > concat > hidden > default on the E region.
    for e in ("cartpole", "walker"):
        e_iqm = [cells[(e, "features", "dual", m, "E")]["iqm"] for m in QUALITY]
        assert e_iqm == sorted(e_iqm)
    assert {a["method"] for a in scores["aggregate"]} == set(QUALITY)
    assert {
        (p["vs"], p["region"]) for p in scores["aggregate_poi"] if p["obs"] == "pixels"
    } == {(m, r) for m in ("default", "hidden", "concat") for r in scoring.REGIONS}
    assert all(p["poi"] > 0.5 for p in scores["aggregate_poi"])
    assert "Nearest-expert ties" in md and "(7.35, 0.5) -> (4.9, 0.5)" in md
    assert "RAW" not in md
    for env in ("cartpole", "walker"):
        assert len(scores["experts"][env]["keys"]) == 20
        assert max(scores["experts"][env]["random"]) < 30  # expert seeds only


def test_report_raw_single_seed_missing_methods(tmp_path):
    runs, out = tmp_path / "runs", tmp_path / "out"
    write_runs(
        str(runs),
        obs=("features",),
        seeds=(0,),
        methods=("default", "hidden"),
        experts=False,
    )
    assert report_cli.main([str(runs), f"out={out}", "reps=20", "drop_seed=8"]) == 0
    res = json.loads((out / "scores.json").read_text())
    md = (out / "table.md").read_text()
    assert "RAW" in md
    head, body = _md_table(md, "Table 1 (ours)")
    assert [r[1] for r in body] == ["default", "hidden"] * 3
    for c in res["cells"]:
        assert (
            c["raw"]
            and c["runs"] == 1
            and c["lo"] == c["hi"] == pytest.approx(c["iqm"])
        )
    assert res["poi"] == [] and res["aggregate_poi"] == []
    assert os.path.exists(out / "aggregate_iqm.png") and not os.path.exists(
        out / "poi.png"
    )


def test_aggregate_uses_the_same_settings_for_every_method(tmp_path):
    # Runs in two of the three settings: the default agent is scored in all three, but
    # the aggregate (and its POI) must cover the same contexts for every method.
    runs, out = tmp_path / "runs", tmp_path / "out"
    write_runs(
        str(runs),
        obs=("features",),
        seeds=(0, 42, 3),
        methods=("default", "crssm"),
        settings=("single_0", "single_1"),
    )
    assert report_cli.main([str(runs), f"out={out}", "reps=20"]) == 0
    res = json.loads((out / "scores.json").read_text())
    both = 0
    for region in scoring.REGIONS:  # I+E exists only in dual, where crssm has no runs
        agg = {a["method"]: a for a in res["aggregate"] if a["region"] == region}
        if "crssm" in agg:
            assert agg["default"]["contexts"] == agg["crssm"]["contexts"]
            both += 1
    assert both == 2
    assert res["aggregate_poi"] and all(
        0.0 <= p["poi"] <= 1.0 for p in res["aggregate_poi"]
    )
    # The report writes the claims beside its tables: cRSSM > default per setting
    # and region of its runs (3 seeds each).
    md = (out / "claims.md").read_text().split("## Claims")[1].split("\n## ")[0]
    rows = [x for x in md.splitlines() if x.startswith("| cRSSM > default |")]
    where = {tuple(c.strip() for c in x.split("|")[2:6]) for x in rows}
    assert where == {
        ("cartpole-features", s, r, "3") for s in ("single_0", "single_1") for r in "IE"
    }


def test_expert_max_normalises_by_the_maximum_return(tmp_path):
    # No expert runs: expert=max scores (return - random) / (500 - random), with the
    # random baseline measured at the nearest expert context (20 for expert seeds).
    runs, out = tmp_path / "runs", tmp_path / "out"
    write_runs(str(runs), obs=("features",), seeds=(0, 42), experts=False)
    assert report_cli.main([str(runs), f"out={out}", "reps=20", "expert=max"]) == 0
    res = json.loads((out / "scores.json").read_text())
    assert res["meta"]["expert"] == "max" and not any(res["meta"]["raw"].values())
    assert res["experts"]["cartpole"]["expert"] == [500.0] * len(
        res["experts"]["cartpole"]["keys"]
    )
    for c in res["comparisons"]:
        ret, score = np.asarray(c["returns"]), np.asarray(c["scores"])
        np.testing.assert_allclose(score, (ret - 20.0) / (500.0 - 20.0), rtol=1e-9)


def test_report_refuses_what_it_cannot_score(tmp_path, capsys):
    runs = tmp_path / "runs"
    write_runs(str(runs), obs=("features",), seeds=(0,), methods=("crssm",))
    bare = tmp_path / "bare"  # a run directory that was never evaluated
    bare.mkdir()
    (bare / "config.json").write_text("{}")
    out = tmp_path / "out"
    cases = [
        ([str(tmp_path / "missing.jsonl")], "no such file or directory"),
        ([str(runs), "reps=abc"], "reps='abc' is not a valid int"),
        ([str(runs), "reps=0"], "reps must be > 0"),
        ([str(runs), "drop_seed=x"], "drop_seed='x'"),
        ([str(runs), "tie=middle"], "tie='middle'"),
        ([str(runs), "expert=best"], "is not one of ['measured', 'max']"),
        ([str(runs), "rep=5"], "did you mean 'reps'"),
        ([str(bare)], f"no eval.jsonl in {bare}"),
        ([str(runs), str(bare)], f"no eval.jsonl in {bare}"),
        ([str(tmp_path / "empty")], "no eval.jsonl in"),
        ([], "give eval.jsonl files"),
    ]
    (tmp_path / "empty").mkdir()
    for args, msg in cases:
        assert report_cli.main([*args, f"out={out}"]) == 2, args
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and msg in err[0], (args, err)
        assert not out.exists()  # nothing written for refused input
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"seed": 0}\nnot json\n')
    assert report_cli.main([str(bad), f"out={out}"]) == 2
    assert f"{bad}:1 is not an eval row" in capsys.readouterr().err


def _random_file(path, env, rows_per_ctx, seeds=scoring.RANDOM_SEEDS):
    """Random rows like eval_run writes: every seed at every unique expert context."""
    with open(path, "w") as f:
        for c in dict.fromkeys(SPACES[env].experts):
            for seed in seeds:
                for mean in rows_per_ctx:
                    row = _row(env, "features", "random", "random", seed, c, -1, mean)
                    f.write(json.dumps(row | {"policy": "random"}) + "\n")


def test_random_baseline_pools_episodes_and_ignores_which_runs(tmp_path):
    # Each file holds two random rows per expert context (23 and 19.6 mean): the
    # baseline pools their episodes (21.3), it does not take the larger, and adding
    # runs (with the same random rows, or an older checkpoint) leaves it unchanged.
    runs = tmp_path / "runs"
    write_runs(str(runs), obs=("features",), seeds=(0, 42), methods=("crssm",))
    for d in runs.glob("*/*"):
        if d.name.isdigit():
            _random_file(d / "eval_random.jsonl", "cartpole", (23.0, 19.6))
    for f in runs.glob("*/*/eval.jsonl"):  # drop write_runs' own random rows
        rows = [json.loads(ln) for ln in f.read_text().splitlines()]
        f.write_text(
            "".join(json.dumps(r) + "\n" for r in rows if r["policy"] != "random")
        )
    ex = runs / "cartpole_experts" / "eval.jsonl"
    ex.write_text(
        "".join(ln + "\n" for ln in ex.read_text().splitlines() if '"random"' not in ln)
    )
    first = report.build_report(
        [str(runs)], str(tmp_path / "a"), reps=20, spaces=SPACES
    )
    np.testing.assert_allclose(first["experts"]["cartpole"]["random"], 21.3)
    # Another run: seed 0 again at an older checkpoint, with the same random rows.
    old = runs / "older" / "0"
    old.mkdir(parents=True)
    src = runs / "cartpole_features_crssm_dual" / "0"
    rows = [json.loads(ln) for ln in (src / "eval.jsonl").read_text().splitlines()]
    (old / "eval.jsonl").write_text(
        "".join(json.dumps(r | {"checkpoint_step": 1000}) + "\n" for r in rows)
    )
    _random_file(old / "eval_random.jsonl", "cartpole", (23.0, 19.6))
    again = report.build_report(
        [str(runs)], str(tmp_path / "b"), reps=20, spaces=SPACES
    )
    np.testing.assert_array_equal(
        again["experts"]["cartpole"]["random"], first["experts"]["cartpole"]["random"]
    )
    assert [c["iqm"] for c in again["cells"]] == [c["iqm"] for c in first["cells"]]
    dropped = [n for n in again["notes"] if str(old / "eval.jsonl") in n]
    assert len(dropped) == 1 and "84 rows" in dropped[0], again["notes"]
    assert "superseded by checkpoint 5000" in dropped[0]
    md = (tmp_path / "b" / "table.md").read_text()
    assert str(old / "eval.jsonl") in md.split("## Notes", 1)[1]
    # Random rows of a seed outside the baseline's are listed, not used.
    _random_file(old / "eval_seed3.jsonl", "cartpole", (400.0,), seeds=(3,))
    third = report.build_report(
        [str(runs)], str(tmp_path / "c"), reps=20, spaces=SPACES
    )
    np.testing.assert_array_equal(
        third["experts"]["cartpole"]["random"], first["experts"]["cartpole"]["random"]
    )
    assert any("eval_seed3.jsonl" in n and "seeds outside" in n for n in third["notes"])


def test_expert_at_or_below_random_is_flagged(tmp_path, capsys):
    runs, out = tmp_path / "runs", tmp_path / "out"
    write_runs(str(runs), obs=("features",), seeds=(0,), methods=("crssm",))
    ex = runs / "cartpole_experts" / "eval.jsonl"
    rows = [json.loads(ln) for ln in ex.read_text().splitlines()]
    for r in rows:  # the (9.8, 0.1) expert scores 5, below the ~20 random return
        if r["setting"] == "specific" and r["context"] == [9.8, 0.1]:
            r["mean"] = 5.0
    ex.write_text("".join(json.dumps(r) + "\n" for r in rows))
    assert report_cli.main([str(runs), f"out={out}", "reps=20"]) == 0
    err = capsys.readouterr().err
    assert "warning: expert (9.8, 0.1) returns 5.0, at or below random" in err
    res = json.loads((out / "scores.json").read_text())
    assert res["experts"]["cartpole"]["at_or_below_random"] == [[9.8, 0.1]]
    assert "at or below random" in (out / "table.md").read_text()
    # An expert equal to random: scores inf, printed n/a, and numpy stays quiet.
    for r in rows:
        if r["setting"] == "specific" and r["context"] == [9.8, 0.1]:
            r["mean"] = 20.0
    ex.write_text("".join(json.dumps(r) + "\n" for r in rows))
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        assert report_cli.main([str(runs), f"out={out}", "reps=20"]) == 0
    err = capsys.readouterr().err
    assert "RuntimeWarning" not in err and len(err.strip().splitlines()) == 1, err
    table = (out / "table.md").read_text()
    assert "inf" not in table and "nan" not in table


def test_plots_label_the_shading_title_the_aggregate_and_keep_legends_off_data(
    tmp_path,
):
    from mjx_dreamer.analysis import plots

    runs, out = tmp_path / "runs", tmp_path / "out"
    write_runs(str(runs), obs=("features",), seeds=(0, 42, 3))
    res = report.build_report([str(runs)], str(out), reps=20, spaces=SPACES)
    comps = {
        (c["env"], c["obs"], c["setting"], c["method"]): c for c in res["comparisons"]
    }
    assert comps
    # Rebuild the dual figure from the Comparison objects the report scored.
    rows, _ = report.load_rows([str(runs)])
    ex = report._experts(
        rows, "cartpole", SPACES["cartpole"], "sampled", [], "measured"
    )
    experts = {"cartpole": dict(zip(("keys", "expert", "random"), ex, strict=True))}
    objs = {}
    for m in QUALITY:
        c = scoring.score_matrix(rows, SPACES["cartpole"], "dual", m, ex)
        objs[("cartpole", "features", "dual", m)] = c
    fig = plots.returns_figure(
        "cartpole", "features", "dual", objs, SPACES["cartpole"], experts
    )
    fig.canvas.draw()
    (legend,) = fig.legends
    texts = [t.get_text() for t in legend.get_texts()]
    assert plots.SE_LABEL in texts and "training range" in texts
    box = legend.get_window_extent()
    for ax in fig.axes:
        assert ax.get_legend() is None
        assert not box.overlaps(ax.get_window_extent())
    fig = plots.aggregate_figure(res["aggregate"])
    assert "IQM" in fig._suptitle.get_text()
    labels = [ax.get_xlabel() for ax in fig.axes]
    assert "expert-normalised IQM" in labels
    assert "optimality gap (expert-normalised)" in labels
    iqm_ax = fig.axes[labels.index("expert-normalised IQM")]
    xs = {ln.get_xdata()[0] for ln in iqm_ax.get_lines()}
    assert {0.0, 1.0} <= xs


def test_gzipped_eval_rows_give_the_same_rows(tmp_path):
    """results/ keeps eval.jsonl gzipped: load_rows reads it as the plain file."""
    plain = tmp_path / "plain"
    write_runs(str(plain), obs=("features",), seeds=(0,), methods=("crssm",))
    zipped = tmp_path / "zipped"
    shutil.copytree(plain, zipped)
    for f in zipped.rglob("eval.jsonl"):
        with open(f, "rb") as src, gzip.open(str(f) + ".gz", "wb") as dst:
            shutil.copyfileobj(src, dst)
        f.unlink()
    a, fa = report.load_rows([str(plain)])
    b, fb = report.load_rows([str(zipped)])
    assert len(fa) == len(fb) > 0 and all(f.endswith(".jsonl.gz") for f in fb)
    strip = lambda rows: [{k: v for k, v in r.items() if k != "_file"} for r in rows]
    assert strip(a) == strip(b) and len(a) > 0
    # Both forms in one folder: the rows are read once, from the plain file.
    for f in plain.rglob("eval.jsonl"):
        shutil.copy(
            zipped / f.relative_to(plain).with_suffix(".jsonl.gz"), str(f) + ".gz"
        )
    c, fc = report.load_rows([str(plain)])
    assert fc == fa and strip(c) == strip(a)


def test_walker_cells_are_compared_with_the_paper_at_the_same_budget():
    """Walker at 100k steps (the study's block) against the appendix table, 500k: Table 1."""
    runs = collections.namedtuple("runs", "steps")
    key = ("walker", "features", "dual", "crssm", "E")
    short, short_title = paper.paper_reference({key[:4]: runs([100_276])})
    long, long_title = paper.paper_reference({key[:4]: runs([500_276])})
    assert short[key] == 0.447 and long[key] == 0.677
    assert short[("walker", "pixels", "single_1", "concat", "I")] == 0.732
    assert "100k" in short_title and "500k" in long_title
    cart = ("cartpole", "features", "dual", "crssm", "E")
    assert short[cart] == long[cart] == 0.997
    assert paper.paper_reference({cart[:4]: runs([50_276])})[0] is paper.PAPER


def test_random_baseline_is_the_same_whichever_runs_come_with_it(tmp_path):
    # A: random rows of 3 episodes; B: of 1 episode (another evaluation). A's cells do
    # not move when B comes along: the baseline is the rows of the most episodes.
    runs = tmp_path / "runs"
    write_runs(str(runs), obs=("features",), seeds=(0, 42), methods=("crssm",))
    alone = report.build_report(
        [str(runs)], str(tmp_path / "a"), reps=20, spaces=SPACES
    )
    fewer = tmp_path / "b"
    fewer.mkdir()
    with open(fewer / "eval.jsonl", "w") as f:
        for c in dict.fromkeys(SPACES["cartpole"].experts):
            for seed in EXPERT_SEEDS:
                row = _row("cartpole", "features", "random", "random", seed, c, -1, 5.0)
                f.write(json.dumps(row | {"policy": "random", "returns": [5.0]}) + "\n")
    both = report.build_report(
        [str(runs), str(fewer)], str(tmp_path / "ab"), reps=20, spaces=SPACES
    )
    assert [c["iqm"] for c in both["cells"]] == [c["iqm"] for c in alone["cells"]]
    assert any("random rows of < 3 episodes" in n for n in both["notes"])
    # Two files whose random rows of the same episode count differ: no one baseline.
    other = tmp_path / "c"
    other.mkdir()
    _random_file(other / "eval.jsonl", "cartpole", (30.0,))
    with pytest.raises(report.ReportError, match="random baselines of .* differ"):
        report.build_report(
            [str(runs), str(other)], str(tmp_path / "ac"), reps=20, spaces=SPACES
        )
    # random=first: the first input's baseline; the other's rows are left out.
    ac = report.build_report(
        [str(runs), str(other)], str(tmp_path / "ac"), 20, spaces=SPACES, random="first"
    )
    assert [c["iqm"] for c in ac["cells"]] == [c["iqm"] for c in alone["cells"]]
    assert any("random=first" in n and "/c/" in n for n in ac["notes"])
    ca = report.build_report(
        [str(other), str(runs)], str(tmp_path / "ca"), 20, spaces=SPACES, random="first"
    )
    assert set(ca["experts"]["cartpole"]["random"].tolist()) == {30.0}
    assert set(alone["experts"]["cartpole"]["random"].tolist()) != {30.0}
    with pytest.raises(report.ReportError, match="random='last'"):
        report.build_report([str(runs)], str(tmp_path / "x"), 20, random="last")
