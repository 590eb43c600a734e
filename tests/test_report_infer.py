"""The report's context=inferred part on synthetic rows (numpy only, a few seconds)."""

import gzip
import json
import os

import numpy as np
from test_report import write_runs
from test_scoring import SPACES

from mjx_dreamer.analysis import report
from mjx_dreamer.loop import infer
from mjx_dreamer.run.inference import INFER_FILE, estimate_fields

OFFSET = 0.1  # every synthetic estimate is the true pole length + 0.1 (normalised)


def _add_inferred(runs, factor):
    """infer.jsonl beside each cRSSM eval.jsonl: returns x factor, estimates off by OFFSET."""
    space = SPACES["cartpole"]
    S = len(infer.RECORD_STEPS)
    for root, _, names in os.walk(runs):
        if "eval.jsonl" not in names or "_crssm_" not in root:
            continue
        rows = [json.loads(ln) for ln in open(os.path.join(root, "eval.jsonl"))]
        out = []
        for r in rows:
            if r["policy"] == "random":
                continue
            true = np.asarray(space.normalize(np.asarray(r["context"], np.float32)))
            est = true + np.array([0.0, OFFSET])
            at = np.broadcast_to(est, (3, S, 2)).copy()
            at[:, -1] = np.nan  # no episode got to the last step count
            r = r | dict(mean=r["mean"] * factor, context_source="inferred")
            r |= dict(inferred_dims=[1])
            r |= estimate_fields(space, r["context"], at, at[:, 0], infer.RECORD_STEPS)
            out.append(r)
        with open(os.path.join(root, INFER_FILE), "w") as f:
            f.writelines(json.dumps(r) + "\n" for r in out)


def test_inferred_rows_get_their_own_tables_and_leave_table_1(tmp_path):
    runs = tmp_path / "runs"
    write_runs(
        str(runs),
        obs=("features",),
        methods=("hidden", "crssm"),
        settings=("single_1",),
    )
    plain = report.build_report(
        [str(runs)], str(tmp_path / "a"), reps=50, spaces=SPACES
    )
    _add_inferred(runs, 0.5)
    res = report.build_report([str(runs)], str(tmp_path / "b"), reps=50, spaces=SPACES)
    # Given-context scoring is unchanged by the inferred rows beside it.
    assert res["cells"] == plain["cells"] and res["aggregate"] == plain["aggregate"]
    a, b = tmp_path / "a", tmp_path / "b"
    assert (a / "table.md").read_text() == (b / "table.md").read_text()
    assert not (a / "inference.md").exists()
    assert len(res["inferred"]["files"]) == 3  # one per cRSSM seed
    names = set(os.listdir(b))
    for kind in ("error", "steps"):
        assert f"infer_{kind}_cartpole_features_single_1_crssm.png" in names
    md = (b / "inference.md").read_text()
    table = md.split("## cartpole features, trained single_1\n\n", 1)[1]
    lines = table.split("\n\n", 1)[0].splitlines()
    labels = [ln.split("|")[1].strip() for ln in lines[2:]]
    assert labels == ["crssm inferred", "crssm given", "hidden"]
    iqm = {
        lab: float(ln.split("|")[3].split()[0])
        for lab, ln in zip(labels, lines[2:], strict=True)
    }
    assert [ln.split("|")[2].strip() for ln in lines[2:]] == ["3", "3", "3"]
    # Returns halved with the context inferred: the expert-normalised IQM drops.
    assert iqm["crssm inferred"] < iqm["crssm given"]
    summary = json.loads((b / "inference.json").read_text())
    err = next(s for s in summary if s.get("mode") == "crssm")["error"]
    scale = (SPACES["cartpole"].train_hi[1] - SPACES["cartpole"].train_lo[1]) / 2
    for region in ("I", "E"):
        np.testing.assert_allclose(err[region]["end_norm"][1], OFFSET, atol=1e-4)
        np.testing.assert_allclose(err[region]["end"][1], OFFSET * scale, atol=1e-4)
        assert err[region]["at_norm"][-1][1] is None  # NaN -> null, no crash
    assert "| I | 3" not in md  # rows counted per seed x context, not per seed
    # Passing an infer.jsonl file itself keeps its rows out of Table 1 too.
    files = [str(p) for p in runs.rglob("*.jsonl")]
    res2 = report.build_report(files, str(tmp_path / "c"), reps=50, spaces=SPACES)
    assert res2["cells"] == plain["cells"]
    assert res2["inferred"]["rows"] == res["inferred"]["rows"]
    # A kept results folder holds infer.jsonl.gz: found as the plain file was.
    for f in runs.rglob(INFER_FILE):
        with open(f, "rb") as src, gzip.open(f"{f}.gz", "wb") as dst:
            dst.write(src.read())
        f.unlink()
    res3 = report.build_report([str(runs)], str(tmp_path / "e"), reps=50, spaces=SPACES)
    assert res3["inferred"]["rows"] == res["inferred"]["rows"]
    assert (tmp_path / "e" / "inference.md").read_text() == md
    # Inferred for one seed only: its given row scores that agent alone, not all three.
    for f in sorted(runs.rglob(INFER_FILE + ".gz"))[1:]:
        f.unlink()
    report.build_report([str(runs)], str(tmp_path / "d"), reps=50, spaces=SPACES)
    md = (tmp_path / "d" / "inference.md").read_text()
    table = md.split("## cartpole features, trained single_1\n\n", 1)[1]
    rows = [ln.split("|") for ln in table.split("\n\n", 1)[0].splitlines()[2:]]
    assert [(r[1].strip(), r[2].strip()) for r in rows] == [
        ("crssm inferred", "1"),
        ("crssm given", "1"),
        ("hidden", "3"),
    ]
    assert float(rows[0][3].split()[0]) < float(rows[1][3].split()[0])
