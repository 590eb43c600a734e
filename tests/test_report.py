"""build_report on synthetic eval.jsonl files (numpy only, a few seconds)."""

import json
import os

import numpy as np
import pandas as pd
import pytest
from test_scoring import SPACES

from mjx_dreamer import report, scoring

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
                            rnd = 20.0 if seed in EXPERT_SEEDS else 100.0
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
                                    rnd,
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
                    rnd = 20.0 + rng.normal(0, 2)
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
    point, ci = cell.replace("*", "").split(" [")
    lo, hi = ci.rstrip("]").split(", ")
    return float(point), float(lo), float(hi)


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
    cells = {tuple(c[k] for k in report._CELL_KEYS): c for c in scores["cells"]}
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
            assert _parse(cell) == tuple(round(c[k], 3) for k in ("iqm", "lo", "hi"))
            assert crow[col] == pytest.approx(c["iqm"])
            assert crow[col + " lo"] == pytest.approx(c["lo"])
            assert c["lo"] <= c["iqm"] <= c["hi"]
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
    assert report.main([str(runs), f"out={out}", "reps=20", "drop_seed=8"]) == 0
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
    assert report.main([str(runs), f"out={out}", "reps=20"]) == 0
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


def test_expert_max_normalises_by_the_maximum_return(tmp_path):
    # No expert runs: expert=max scores (return - random) / (500 - random), with the
    # random baseline measured at the nearest expert context (20 for expert seeds).
    runs, out = tmp_path / "runs", tmp_path / "out"
    write_runs(str(runs), obs=("features",), seeds=(0, 42), experts=False)
    assert report.main([str(runs), f"out={out}", "reps=20", "expert=max"]) == 0
    res = json.loads((out / "scores.json").read_text())
    assert res["meta"]["expert"] == "max" and not any(res["meta"]["raw"].values())
    assert res["experts"]["cartpole"]["expert"] == [500.0] * len(
        res["experts"]["cartpole"]["keys"]
    )
    for c in res["comparisons"]:
        ret, score = np.asarray(c["returns"]), np.asarray(c["scores"])
        np.testing.assert_allclose(score, (ret - 20.0) / (500.0 - 20.0), rtol=1e-9)
    with pytest.raises(SystemExit, match="measured or max"):
        report.main([str(runs), f"out={out}", "expert=best"])
