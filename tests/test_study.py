"""study.py: block definitions, argument checks, convergence and claims (no training),
plus one whole debug-sized block under -m slow."""

import json
import os

import pytest
from conftest import run_cli

import envs
from mjx_dreamer import config as C
from mjx_dreamer.agent.context import method
from mjx_dreamer.cli import dream as dream_cli
from mjx_dreamer.cli import study, study_keep
from mjx_dreamer.cli import study_extras as extras
from mjx_dreamer.cli import study_together as together
from mjx_dreamer.config import specs
from mjx_dreamer.loop import cores as cores_
from mjx_dreamer.run import files


def test_blocks_cover_table_1_and_share_default_with_hidden():
    b = study.BLOCKS["cartpole-features"]
    opts, _ = study.parse(["seeds=3", "out=/tmp/x"])
    cfgs = {p.name: C.parse(study.program_args(opts, p, [])) for p in b.programs}
    assert cfgs["hidden"].setting == ("default", "single_0", "single_1", "dual")
    for name in ("concat", "crssm"):
        assert cfgs[name].setting == ("single_0", "single_1", "dual")
        assert cfgs[name].mode == name
    assert all(c.seeds == C.SEED_LABELS[:3] for c in cfgs.values())
    assert all(
        c.model.deter == C.parse(["model=study"]).model.deter for c in cfgs.values()
    )
    # Another preset in the overrides replaces model=study (the CPU protocol).
    cpu = study.program_args(opts, b.programs[0], ["model=cpu"])
    assert (
        "model=study" not in cpu and C.parse(cpu).model == C.parse(["model=cpu"]).model
    )
    walker = study.BLOCKS["walker-features"]
    assert walker.steps == 100_000 and walker.programs[-1].setting == "experts"
    wopts, _ = study.parse(["block=walker-features", "seeds=3", "out=/tmp/x"])
    budget = lambda *o: C.parse(study.program_args(wopts, walker.programs[1], list(o)))
    assert budget().train.steps == 100_000
    # steps= in the overrides replaces the block's budget (a debug-sized Walker check).
    assert budget("steps=324").train.steps == 324
    assert budget("train.steps=500").train.steps == 500
    # The experts program's 5 seeds cap seeds=: seeds= and seed_set= split it in pieces.
    experts = walker.programs[-1]
    n_seeds = lambda *a: (
        C.parse(
            study.program_args(
                study.parse([*a, "block=walker-features"])[0], experts, []
            )
        ).seeds
    )
    assert n_seeds() == C.SEED_LABELS[:5]
    assert n_seeds("seeds=2") == C.SEED_LABELS[:2]
    assert n_seeds("seeds=2", "seed_set=1") == (10000, 10001)
    assert n_seeds("seeds=1", "seed_set=2") == (20000,)
    # The default-context method is the hidden agent trained at the default context.
    assert method("hidden", "default") == "default"
    assert (
        method("hidden", "dual") == "hidden" and method("crssm", "default") == "crssm"
    )


def test_a_slice_restricts_each_program_to_the_settings_and_names_it_so():
    b = study.BLOCKS["cartpole-features"]
    assert study.programs(b) == b.programs
    sl = {p.name: p for p in study.programs(b, "single_1")}
    assert set(sl) == {"hidden-single_1", "crssm-single_1", "concat-single_1"}
    assert {p.setting for p in sl.values()} == {"single_1"}
    assert [p.name for p in study.programs(b, "default")] == ["hidden-default"]
    both = study.programs(b, "default,dual")
    assert [(p.name, p.setting) for p in both] == [
        ("hidden-default+dual", "default,dual"),
        ("crssm-dual", "dual"),
        ("concat-dual", "dual"),
    ]
    only = study.programs(b, "single_1", "crssm")
    assert [p.name for p in only] == ["crssm-single_1"]
    assert [p.name for p in study.programs(b, "", "concat,hidden")] == [
        "hidden",
        "concat",
    ]
    opts, _ = study.parse(["settings=single_1", "out=/tmp/x"])
    cfg = C.parse(study.program_args(opts, sl["crssm-single_1"], []))
    assert cfg.setting == ("single_1",) and cfg.run_dir == "/tmp/x/crssm-single_1"


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["block=cartpole"], "block='cartpole' is not one of"),
        (["seeds=0"], "seeds must be"),
        (["seeds=11"], "seeds must be"),
        (["episodes=0"], "episodes must be"),
        (["model.detr=3"], "did you mean 'model.deter'"),
        (["settings=single_2"], "not in this block's settings"),
        (["settings=experts"], "not in this block's settings"),  # Walker's only
        (["programs=cRSSM"], "not in this block's programs"),
        (["infer=maybe"], "not a bool"),
        (["infer_points=1"], "infer_points must be"),
        (["infer_episodes=-1"], "infer_episodes must be"),
        # keys each program of the block sets itself
        (["mode=hidden"], "mode= is the block's to set"),
        (["setting=dual"], "setting= is the block's to set"),
        (["env=walker"], "env= is the block's to set"),
        (["obs=pixels"], "obs= is the block's to set"),
        (["run_dir=runs/x"], "run_dir= is the block's to set"),
        (["resume=runs/x"], "resume= is the block's to set"),
    ],
)
def test_bad_study_arguments_are_refused(argv, needle):
    with pytest.raises(C.ConfigError, match=needle):
        study.parse(argv)


def test_together_needs_a_core_per_program_and_names_programs_that_fail(monkeypatch):
    """together=k is refused past the cores this process may use; children that fail
    (here: train.py refusing a key, before any compile) are named with their exit."""
    with monkeypatch.context() as m:  # two usable cores, whatever this machine has
        m.setattr(os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
        with pytest.raises(C.ConfigError, match="together=3 needs a core per program"):
            study.parse(["together=3", "out=/tmp/x"])
        assert study.parse(["together=2", "out=/tmp/x"])[0].together == 2
    jobs = [("a", ["env=cartpole", "nonsense=1"]), ("b", ["env=nowhere"])]
    with pytest.raises(ValueError, match=r"a \(exit 2\), b \(exit 2\)"):
        together.train_together(jobs)


def test_convergence_reads_per_agent_returns(tmp_path):
    cfg = C.parse(["mode=hidden", "setting=default,dual", "seeds=0,42"])
    (tmp_path / "config.json").write_text(C.dumps(cfg))
    chunks = [[20, 480, 30, 100], [60, 300, 476, 200]]  # agents: setting-major
    rows = [{"phase": "prefill", "env_steps": 1000}]
    rows += [
        {"phase": "train", "env_steps": 2000 * (i + 1), "per_agent": {"env/return": r}}
        for i, r in enumerate(chunks)
    ]
    (tmp_path / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    got = study.convergence(str(tmp_path), 475.0)
    assert [(g["setting"], g["seed"]) for g in got] == [
        ("default", 0),
        ("default", 42),
        ("dual", 0),
        ("dual", 42),
    ]
    assert [g["reached_at"] for g in got] == [None, 2000, 4000, None]
    assert [g["last"] for g in got] == [60, 300, 476, 200]
    assert [g["best"] for g in got] == [60, 480, 476, 200]


def test_convergence_of_an_experts_program_follows_the_agent_order(tmp_path):
    """setting=experts is 20 agents per seed (one per unique expert context), seed-major
    within the setting: convergence names each agent's seed and context in that order."""
    cfg = C.parse(["env=walker", "mode=hidden", "setting=experts", "seeds=0,42"])
    (tmp_path / "config.json").write_text(C.dumps(cfg))
    experts = envs.context_space("walker").unique_experts
    assert len(experts) == 20
    returns = [float(i) for i in range(40)]  # agent i returns i
    rows = [{"phase": "train", "env_steps": 4000, "per_agent": {"env/return": returns}}]
    (tmp_path / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    got = study.convergence(str(tmp_path), study.TARGETS.get("walker"))
    assert len(got) == 40
    assert [g["seed"] for g in got] == [0] * 20 + [42] * 20
    assert [tuple(g["context"]) for g in got] == experts * 2
    assert [g["last"] for g in got] == returns
    assert all(g["setting"] == "specific" and g["reached_at"] is None for g in got)
    # The dream script's agent= range comes from the same order: 40 agents here.
    files.write_checked(str(tmp_path / "checkpoint.msgpack"), b"\x80")
    assert dream_cli.parse([str(tmp_path), "agent=39"])[1].agent == 39
    with pytest.raises(ValueError, match="out of range .the run has 40"):
        dream_cli.parse([str(tmp_path), "agent=40"])


def test_status_prices_the_chunks_to_go_at_the_median_of_the_recent_ones(
    tmp_path, capsys
):
    import msgpack

    from mjx_dreamer.cli import study_status

    cfg = C.parse(["model=debug", "steps=4000"])
    total = C.num_chunks(cfg)
    assert total > 6
    d = tmp_path / "crssm-dual"
    d.mkdir()
    (d / "config.json").write_text(C.dumps(cfg))
    # A first chunk with the compile, one paused chunk, and chunk 5 twice (a resume
    # wrote it again): the median of the last five chunks' times is 10 s.
    times = [
        (1, 95.0),
        (2, 10.0),
        (3, 11.0),
        (4, 300.0),
        (5, 50.0),
        (5, 9.0),
        (6, 10.0),
    ]
    rows = [{"phase": "prefill", "chunk": 0, "time": 3.0}]
    rows += [{"phase": "train", "chunk": c, "time": t} for c, t in times]
    (d / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    payload = msgpack.packb({"meta": json.dumps({"chunk": 4, "env_steps": 1234})})
    files.write_checked(str(d / "checkpoint.msgpack"), payload)
    (tmp_path / "hidden-dual").mkdir()
    (tmp_path / "hidden-dual" / "eval.jsonl").write_text("{}\n")
    got = study_status.report(
        str(tmp_path), ["hidden-dual", "crssm-dual", "concat-dual"]
    )
    assert [g["state"] for g in got] == ["evaluated", "training", "not started"]
    assert got[1]["chunks_done"] == 6 and got[1]["chunks"] == total
    assert got[1]["s_per_chunk"] == 10.0  # chunks 2-6: 10, 11, 300, 9, 10
    assert got[1]["left_s"] == 10.0 * (total - 6)
    assert got[1]["checkpoint_steps"] == 1234
    lines = capsys.readouterr().out.splitlines()
    assert lines[1].startswith(
        f"[study] crssm-dual: chunk 6 of {total}, 10.0 s per chunk"
    )
    assert "checkpoint at 1234 env steps" in lines[1]
    assert lines[-1] == "[study] programs without a timed chunk yet: no total estimate"
    study_status.report(str(tmp_path), ["hidden-dual", "crssm-dual"])
    left = 10.0 * (total - 6) / 60
    assert capsys.readouterr().out.splitlines()[-1] == (
        f"[study] about {left:.1f} min of training left in all"
    )
    # together=k trains the programs to go k at a time: each group costs its longest.
    assert study_status.total_left([5.0, 3.0, 4.0], together=2) == 9.0
    assert study_status.total_left([5.0, 3.0, 4.0]) == 12.0
    # As a user asks: the study command of the slice, with status=true (nothing trains).
    got = run_cli(
        "study.py", "settings=dual", "programs=crssm", f"out={tmp_path}", "status=true"
    )
    assert got.returncode == 0, got.stderr
    assert got.stdout.startswith(f"[study] crssm-dual: chunk 6 of {total}, 10.0 s")


def test_expert_parts_split_the_experts_program_into_disjoint_pieces(tmp_path):
    """expert_part=i,n trains part i of n of the expert contexts, in their order, as
    experts-part<i>of<n>: the parts of n cover the 20 contexts once, each agent keeps
    its seed's key (so a part's agents are the whole program's), and only the experts
    program is split."""
    space = envs.context_space("walker")
    every = space.unique_experts
    parts = []
    for i in (1, 2, 3):
        opts, _ = study.parse(
            [
                "block=walker-features",
                "programs=experts",
                f"expert_part={i},3",
                "seeds=2",
                f"out={tmp_path}",
            ]
        )
        (p,) = study._selected(opts)
        assert p.name == f"experts-part{i}of3"
        cfg = C.parse(study.program_args(opts, p, []))
        assert cfg.expert_part == (i, 3) and cfg.run_dir.endswith(p.name)
        got = specs.agent_specs(cfg, space)
        assert [s.seed for s in got] == [0] * (len(got) // 2) + [42] * (len(got) // 2)
        parts.append([s.context for s in got[: len(got) // 2]])
    assert [len(c) for c in parts] == [6, 7, 7]
    assert sum(parts, []) == every
    whole = C.parse(["env=walker", "mode=hidden", "setting=experts", "seeds=0"])
    assert [s.context for s in specs.agent_specs(whole, space)] == every
    opts, _ = study.parse(
        ["block=walker-features", "expert_part=1,2", f"out={tmp_path}"]
    )
    names = [p.name for p in study._selected(opts)]
    assert names == ["hidden", "crssm", "concat", "experts-part1of2"]
    for argv, needle in (
        (["programs=crssm", "expert_part=1,2"], "which this command does not run"),
        (["programs=experts", "expert_part=3,2"], "1 <= i <= n <= 20"),
        (["programs=experts", "expert_part=1,21"], "1 <= i <= n <= 20"),
        (["programs=experts", "expert_part=2"], "must be i,n"),
        (["programs=experts", "expert_part=0,2"], "expert_part must be > 0"),
    ):
        with pytest.raises(C.ConfigError, match=needle):
            study.parse(["block=walker-features", *argv, f"out={tmp_path}"])
    with pytest.raises(C.ConfigError, match="splits setting=experts only"):
        C.parse(["env=walker", "setting=dual", "expert_part=1,2"])


def test_seed_parts_split_every_program_into_disjoint_seed_pieces(tmp_path):
    """seed_part=i,n trains part i of n of each program's seeds as <name>-seeds<i>of<n>:
    the parts cover the seeds once, in order, the experts' own 5 seeds included."""
    got: dict[str, list[int]] = {}
    for i in (1, 2, 3):
        opts, _ = study.parse(
            ["block=walker-features", f"seed_part={i},3", f"out={tmp_path}"]
        )
        sel = study._selected(opts)
        assert [p.name for p in sel] == [
            f"{n}-seeds{i}of3" for n in ("hidden", "crssm", "concat", "experts")
        ]
        for p in sel:
            cfg = C.parse(study.program_args(opts, p, []))
            assert cfg.run_dir.endswith(p.name)
            got.setdefault(p.name.split("-")[0], []).append(list(cfg.seeds))
    assert got["crssm"] == [
        list(C.SEED_LABELS[a:b]) for a, b in ((0, 4), (4, 7), (7, 10))
    ]
    assert got["experts"] == [
        list(C.SEED_LABELS[a:b]) for a, b in ((0, 2), (2, 4), (4, 5))
    ]
    for argv, needle in (
        (["seed_part=3,2"], "1 <= i <= n <= 5"),
        (["programs=crssm", "seed_part=1,11"], "1 <= i <= n <= 10"),
        (["programs=crssm", "seed_part=2"], "must be i,n"),
    ):
        with pytest.raises(C.ConfigError, match=needle):
            study.parse(["block=walker-features", *argv, f"out={tmp_path}"])


def test_a_study_of_expert_pieces_alone_skips_the_report(tmp_path, capsys):
    """Expert runs only normalise a block's scores: with no method program evaluated
    beside them the study says so instead of failing on the report."""
    run = tmp_path / "experts-part1of2"
    run.mkdir()
    argv = ["env=walker", "mode=hidden", "setting=experts", "expert_part=1,2"]
    (run / "config.json").write_text(C.dumps(C.parse(argv)))
    study_keep.report_block(str(tmp_path), "", "measured", True, [str(run)])
    assert "no report yet" in capsys.readouterr().out
    assert not (tmp_path / "report").exists()


def test_keep_adds_a_fresh_out_folders_programs_to_the_kept_ones(tmp_path, monkeypatch):
    """A slice run from an empty out= (a new clone, a GPU host) into a keep= folder that
    holds earlier programs: study.json and the report keep them beside the new one."""
    from mjx_dreamer.cli import report as report_cli

    out, kept = tmp_path / "out", tmp_path / "kept"
    cfg = C.dumps(C.parse(["env=cartpole", "mode=hidden", "setting=dual"]))
    for folder, name, file in (
        (kept, "old", "eval.jsonl.gz"),
        (out, "new", "eval.jsonl"),
    ):
        (folder / name).mkdir(parents=True)
        (folder / name / "config.json").write_text(cfg)
        (folder / name / file).write_bytes(b"")
    (kept / "report").mkdir()  # not a program
    old = {"programs": {"old": {"train_seconds": 7.0}}, "devices": [{"device": "H100"}]}
    json.dump(old | {"seeds": 10}, open(kept / "study.json", "w"))
    log = {"programs": {"new": {"train_seconds": 2.0}}, "devices": [{"device": "cpu"}]}
    json.dump(log | {"seeds": 5}, open(out / "study.json", "w"))
    calls = []
    monkeypatch.setattr(report_cli, "main", lambda argv: calls.append(argv) or 0)
    study_keep.keep(str(out / "new"), str(kept / "new"))
    for _ in range(2):  # a rerun adds nothing twice
        study_keep.report_block(str(out), str(kept), "max", True, [str(out / "new")])
    merged = json.load(open(kept / "study.json"))
    assert merged["programs"] == {"old": {"train_seconds": 7.0}} | log["programs"]
    assert merged["devices"] == [{"device": "H100"}, {"device": "cpu"}]
    assert merged["seeds"] == 5  # the last command's
    assert (kept / "new" / "eval.jsonl.gz").exists()
    args = ["expert=max", "random=first"]
    assert calls[0] == [str(out / "new"), *args, f"out={out / 'report'}"]
    # In study.json's order, not the names': the first program's random baseline
    # stays the report's as later pieces arrive.
    assert calls[1] == [
        str(kept / "old"),
        str(kept / "new"),
        *args,
        f"out={kept / 'report'}",
    ]


def test_baselines_false_leaves_the_random_baselines_and_the_report_to_keep(
    tmp_path, monkeypatch, capsys
):
    """A later piece of a block from a fresh out= (a GPU host): with baselines=false its
    program is evaluated without the random baselines, and only keep='s report, which
    holds the block's first piece, is made; by default the first program gets them."""
    from mjx_dreamer.cli import report as report_cli
    from mjx_dreamer.run import evaluation, trainer

    asked = []

    def evaluate_run(d, episodes, random_baseline=True):
        asked.append(random_baseline)
        open(os.path.join(d, evaluation.EVAL_FILE), "w").close()
        return {"agents": 1}

    def train(cfg):
        os.makedirs(cfg.run_dir)
        open(os.path.join(cfg.run_dir, "config.json"), "w").write(C.dumps(cfg))

    calls = []
    monkeypatch.setattr(trainer, "train", train)
    monkeypatch.setattr(evaluation, "evaluate_run", evaluate_run)
    monkeypatch.setattr(study, "convergence", lambda d, target: [])
    monkeypatch.setattr(report_cli, "main", lambda argv: calls.append(argv) or 0)
    kept = tmp_path / "kept"
    (kept / "first").mkdir(parents=True)
    (kept / "first" / "config.json").write_text(
        C.dumps(C.parse(["env=cartpole", "mode=crssm", "setting=dual"]))
    )
    (kept / "first" / "eval.jsonl.gz").write_bytes(b"")
    json.dump({"programs": {"first": {}}}, open(kept / "study.json", "w"))
    piece = ["programs=hidden", "settings=dual", "seeds=1", f"keep={kept}"]
    for i, (flag, random_rows) in enumerate([("false", False), ("true", True)]):
        out = tmp_path / f"out{i}"
        study.run(*study.parse([*piece, f"out={out}", f"baselines={flag}"]))
        assert asked[-1] is random_rows
    said = capsys.readouterr().out
    assert said.count("no report of") == 1 and "baselines=false" in said
    reports = [a[-1] for a in calls]
    keep_report = f"out={kept / 'report'}"
    # baselines=false: keep='s report only; by default out's report, then keep='s
    assert reports == [keep_report, f"out={tmp_path / 'out1' / 'report'}", keep_report]
    assert calls[0][:2] == [str(kept / "first"), str(kept / "hidden-dual")]


def test_a_second_seed_set_uses_labels_no_other_set_uses():
    b = study.BLOCKS["cartpole-features"]
    opts, _ = study.parse(["seed_set=1", "settings=dual", "out=/tmp/x"])
    sel = study._selected(opts)
    assert [p.name for p in sel] == [
        "hidden-dual-set1",
        "crssm-dual-set1",
        "concat-dual-set1",
    ]
    cfg = C.parse(study.program_args(opts, sel[1], []))
    assert cfg.run_dir == "/tmp/x/crssm-dual-set1" and cfg.mode == "crssm"
    assert cfg.seeds == tuple(10_000 + i for i in range(10))
    sets = [set(C.seed_labels(k, 10)) for k in range(4)]
    assert all(not (a & b) for i, a in enumerate(sets) for b in sets[i + 1 :])
    assert C.seed_labels(0, 10) == C.SEED_LABELS
    assert [C.seed_set_of(s) for s in (1337, 10_003, 20_009, 20_010, 5)] == [
        0,
        1,
        2,
        None,
        None,
    ]
    assert study.programs(b, "dual")[0].name == "hidden-dual"  # set 0 keeps its names
    with pytest.raises(C.ConfigError, match="seed_set must be"):
        study.parse(["seed_set=-1"])


def test_dreams_show_the_first_agent_trained_on_varied_pole_lengths():
    parse = lambda *a: C.parse(["env=cartpole", "obs=pixels", "mode=crssm", *a])
    assert (
        extras.dream_agent(parse("setting=single_0,single_1,dual", "seeds=0,42")) == 2
    )
    assert extras.dream_agent(parse("setting=dual", "seeds=0,42")) == 0
    assert extras.dream_agent(parse("setting=single_0,dual", "seeds=0,42")) == 2
    assert extras.dream_agent(parse("setting=single_0", "seeds=0")) == 0


@pytest.mark.slow
def test_whole_debug_block_trains_evaluates_reports_and_resumes(tmp_path):
    out = tmp_path / "block"
    args = ["seeds=1", "episodes=2", "model=debug", "steps=900", f"out={out}"]
    done = run_cli("study.py", *args, timeout=1800)
    assert done.returncode == 0, done.stderr[-2000:]
    for p in ("hidden", "concat", "crssm"):
        assert (out / p / "eval.jsonl").exists()
    rows = [json.loads(x) for x in open(out / "hidden" / "eval.jsonl")]
    modes = {(r["mode"], r["setting"]) for r in rows}
    assert ("default", "default") in modes and ("hidden", "dual") in modes
    assert ("random", "random") in modes
    assert not any(
        r["mode"] == "random"
        for r in map(json.loads, open(out / "crssm" / "eval.jsonl"))
    )
    log = json.load(open(out / "study.json"))
    assert set(log["programs"]) == {"hidden", "concat", "crssm"}
    assert (out / "report" / "claims.md").exists()
    before = os.path.getmtime(out / "crssm" / "eval.jsonl")
    again = run_cli("study.py", *args, timeout=600)  # resumes: nothing to train
    assert again.returncode == 0 and again.stdout.count("evaluated already") == 3
    assert os.path.getmtime(out / "crssm" / "eval.jsonl") == before


@pytest.mark.slow
def test_slices_of_a_block_accumulate_into_one_report(tmp_path):
    out = tmp_path / "block"
    common = ["seeds=1", "episodes=2", "model=debug", "steps=900", f"out={out}"]
    first = run_cli("study.py", *common, "settings=single_1", "programs=crssm")
    assert first.returncode == 0, first.stderr[-2000:]
    assert sorted(p.name for p in out.iterdir() if p.is_dir()) == [
        "crssm-single_1",
        "report",
    ]
    second = run_cli("study.py", *common, "settings=default", timeout=600)
    assert second.returncode == 0, second.stderr[-2000:]
    rows = lambda p: [json.loads(x) for x in open(out / p / "eval.jsonl")]
    # the random baselines come once, with the first program evaluated in the block
    assert any(r["mode"] == "random" for r in rows("crssm-single_1"))
    assert not any(r["mode"] == "random" for r in rows("hidden-default"))
    assert {(r["mode"], r["setting"]) for r in rows("hidden-default")} == {
        ("default", "default")
    }
    # the second command's report covers both slices
    table = (out / "report" / "table.md").read_text()
    assert "| single_1 | crssm |" in table
    assert "| single_1 | default |" in table
    log = json.load(open(out / "study.json"))
    assert set(log["programs"]) == {"crssm-single_1", "hidden-default"}


@pytest.mark.slow
def test_programs_trained_together_each_run_on_one_core_as_they_would_alone(tmp_path):
    """together=2 trains two programs at once, each in a process on one core with one
    XLA device; each learns what train.py gives the same arguments on one core (the
    thread count, not only the device count, orders XLA's float sums)."""
    out = tmp_path / "block"
    args = ["settings=single_1", "programs=crssm,concat", "seeds=1", "episodes=1"]
    args += ["model=debug", "steps=324", "train.train_ratio=16", f"out={out}"]
    done = run_cli("study.py", *args, "together=2", timeout=1800)
    assert done.returncode == 0, done.stderr[-2000:]
    first = min(os.sched_getaffinity(0))  # the first program gets the first core
    assert f"crssm-single_1: on cores {first}" in done.stdout
    log = json.load(open(out / "study.json"))["programs"]
    rows = lambda d: [json.loads(x) for x in open(d / "metrics.jsonl")]
    for name in ("crssm-single_1", "concat-single_1"):
        assert log[name]["together"] == 2 and log[name]["train_seconds"] > 0
        assert (out / name / "eval.jsonl").exists()
        assert rows(out / name)[0]["devices"] == 1
    flags = cores_.with_host_devices(os.environ.get("XLA_FLAGS", ""), 1)
    env = {**os.environ, "XLA_FLAGS": flags}  # the tests' other XLA flags kept
    alone = tmp_path / "alone"
    argv = log["crssm-single_1"]["args"]
    argv = [a for a in argv if not a.startswith("run_dir=")] + [f"run_dir={alone}"]
    cores = os.sched_getaffinity(0)
    os.sched_setaffinity(
        0, {min(cores)}
    )  # the child inherits one core, as together=2's
    try:
        done = run_cli("train.py", *argv, env=env, timeout=900)
    finally:
        os.sched_setaffinity(0, cores)
    assert done.returncode == 0, done.stderr[-2000:]
    drop = lambda r: {k: v for k, v in r.items() if k not in ("time", "fps")}
    got, want = rows(out / "crssm-single_1"), rows(alone)
    assert len(got) == len(want) >= 2  # the prefill and a chunk at least
    assert [drop(r) for r in got] == [drop(r) for r in want]


def _block_with_extras(tmp_path, block, setting, *extra):
    """One debug crssm program of `block` in one setting, evaluated, then its extras, kept."""
    out, kept = tmp_path / "block", tmp_path / "kept"
    args = [f"block={block}", f"settings={setting}", "programs=crssm", "seeds=1"]
    args += ["episodes=1", "model=debug", "steps=324", "train.train_ratio=16"]
    done = run_cli(
        "study.py", *args, *extra, f"out={out}", f"keep={kept}", timeout=3000
    )
    assert done.returncode == 0, done.stderr[-2000:]
    name = f"crssm-{setting}"
    rec = json.load(open(out / "study.json"))["programs"][name]
    return out / name, kept / name, rec


def _inferred_rows(path, setting):
    rows = [json.loads(x) for x in open(path)]
    assert rows and all(r["context_source"] == "inferred" for r in rows)
    assert {r["setting"] for r in rows} == {setting}
    return rows


@pytest.mark.slow
def test_a_walker_program_is_trained_evaluated_and_its_context_inferred(tmp_path):
    """The Walker block's path before a GPU runs it: infer=true after evaluation."""
    run, kept, rec = _block_with_extras(
        tmp_path, "walker-features", "dual", "infer=true", "infer_episodes=2"
    )
    rows = _inferred_rows(run / "infer.jsonl", "dual")
    assert {r["env"] for r in rows} == {"walker"}
    assert {len(r["returns"]) for r in rows} == {2}  # eval.jsonl has episodes=1
    assert rec["infer"] == {"episodes": 2, "candidates": 121, "chunk": 121}
    assert rec["infer_seconds"] > 0 and (kept / "infer.jsonl.gz").exists()


@pytest.mark.slow
def test_a_pixel_program_is_trained_evaluated_inferred_and_dreamed(tmp_path):
    """The pixel block's whole path: train, evaluate, infer, dream, keep the small files.
    Pole length alone is inferred (5 candidates; both dims at 11 points: 121, too slow here)."""
    run, kept, rec = _block_with_extras(
        tmp_path,
        "cartpole-pixels",
        "single_1",
        "infer=true",
        "infer_points=5",
        "dreams=true",
    )
    rows = _inferred_rows(run / "infer.jsonl", "single_1")
    assert {r["obs"] for r in rows} == {"pixels"}
    assert {r["infer"]["points"] for r in rows} == {5} and rec["infer"][
        "candidates"
    ] == 5
    summary = json.load(open(run / "dreams" / "dreams.json"))
    assert rec["dreams"]["agent"] == 0 and rec["dreams"]["seed"] == summary["seed"]
    pngs = sorted(p.name for p in (kept / "dreams").glob("*.png"))
    assert pngs and pngs == sorted(p.name for p in (run / "dreams").glob("*.png"))
    assert (kept / "dreams" / "dreams.json").exists()
    assert not list((kept / "dreams").glob("*.gif"))


def test_a_failed_extra_is_recorded_and_the_next_one_still_runs(tmp_path, monkeypatch):
    """Inference out of device memory: dreams still run, study.json says why, the block
    ends with exit 1 naming it, and a rerun retries only what failed."""
    from mjx_dreamer.analysis import dreams
    from mjx_dreamer.run import inference

    d = tmp_path / "crssm-dual"
    d.mkdir()
    cfg = C.parse(["env=cartpole", "obs=pixels", "mode=crssm", "setting=dual"])
    json.dump(C.to_dict(cfg), open(d / "config.json", "w"))
    opts, _ = study.parse(["block=cartpole-pixels", "infer=true", "dreams=true"])
    (p,) = study.programs(study.BLOCKS["cartpole-pixels"], "dual", "crssm")

    def out_of_memory(*a, **k):
        raise RuntimeError("RESOURCE_EXHAUSTED: Out of memory allocating 98 GiB\ntrace")

    def dream_run(run_dir, agent, out):
        os.makedirs(out)
        json.dump({}, open(os.path.join(out, "dreams.json"), "w"))
        return {"out": out, "setting": "dual", "seed": 0, "checkpoint_step": 9}

    monkeypatch.setattr(inference, "evaluate_inferred", out_of_memory)
    monkeypatch.setattr(dreams, "dream_run", dream_run)
    rec = {}
    assert extras.run_extras(opts, p, str(d), rec, True) == ["infer", "dreams"]
    assert (
        "Out of memory allocating 98 GiB trace" == rec["infer_error"].split(": ", 1)[1]
    )
    assert rec["dreams"]["agent"] == 0 and (d / "dreams" / "dreams.json").exists()
    with pytest.raises(ValueError, match="crssm-dual infer failed"):
        study._raise_failed(["crssm-dual infer"], "study.json")
    study._raise_failed([], "study.json")  # nothing failed: no error

    info = {"episodes": 2, "candidates": 25, "chunk": 25}
    monkeypatch.setattr(inference, "evaluate_inferred", lambda *a, **k: info)
    assert extras.run_extras(opts, p, str(d), rec, True) == [
        "infer"
    ]  # the dreams exist
    assert "infer_error" not in rec and rec["infer"] == info
