"""Config parsing: presets before leaves, suggestions, coercion, round trip."""

import dataclasses
import glob
import json
import os
import subprocess
import sys

import pytest
from conftest import ROOT

from mjx_dreamer import config as C
from mjx_dreamer.cli import common
from mjx_dreamer.cli import train as train_cli
from mjx_dreamer.config import help as config_help


def test_defaults_are_the_paper_config():
    cfg = C.parse([])
    assert (
        cfg.model.deter == 512
        and cfg.model.enc_units == 1024
        and cfg.model.enc_layers == 5
    )
    assert (cfg.train.batch, cfg.train.length, cfg.train.train_ratio) == (16, 64, 512.0)
    # 512 replayed steps per env step with B*T = 1024 and 4 envs -> 2 updates/iteration.
    assert cfg.block == (1, 2)
    assert cfg.total_steps == 50_000
    assert C.parse(["env=walker"]).total_steps == 500_000


@pytest.mark.parametrize(
    "argv", [["env=cartpole"], ["env=walker"], ["model=debug", "steps=1234"]]
)
def test_default_replay_never_evicts_and_budget_overshoot_is_under_a_chunk(argv):
    cfg = C.parse(argv)
    n = cfg.env.num_envs
    chunk = C.iters_per_chunk(cfg) * n
    written = cfg.prefill_iters * n + C.num_chunks(cfg) * chunk  # rows the run adds
    assert -(-cfg.capacity // n) * n >= written  # the per-env rings hold every row
    assert 0 <= written - cfg.total_steps < chunk


def test_preset_applies_before_leaf_regardless_of_order():
    a = C.parse(["model.deter=32", "model=debug"])
    b = C.parse(["model=debug", "model.deter=32"])
    assert a == b and a.model.deter == 32 and a.model.stoch == 8
    # model=debug picks the debug train preset unless train= is given.
    assert a.train.batch == 4
    assert C.parse(["model=debug", "train=paper"]).train.batch == 16


def test_coercion_and_aliases():
    cfg = C.parse(
        [
            "seeds=0,42,1337",
            "steps=10_000",
            "obs=pixels",
            "env.time_limit_terminal=false",
            "setting=single_0,dual",
        ]
    )
    assert cfg.seeds == (0, 42, 1337) and cfg.train.steps == 10_000
    assert cfg.env.obs == "pixels" and cfg.env.time_limit_terminal is False
    assert cfg.setting == ("single_0", "dual")


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["modle=crssm"], "did you mean 'mode'"),
        (["train.batchsize=3"], "did you mean 'train.batch'"),
        (["mode=crsm"], "did you mean 'crssm'"),
        (["setting=dul"], "did you mean 'dual'"),
        (["env=walkr"], "not a preset"),
        (["train.batch=abc"], "not a valid int"),
        (["train.batch=0"], "train.batch must be > 0"),
        (["mode"], "key=value"),
        (["setting=specific"], "env.context"),
        (["mode=default", "setting=single_0"], "default context only"),
        (["env=cartpole", "env.solver=dm_control"], "env=walker only"),
        (["env.solver=exact"], "not one of"),
    ],
)
def test_bad_input_has_a_clear_error(argv, needle):
    with pytest.raises(C.ConfigError, match=needle.replace("(", r"\(")):
        C.parse(argv)


def test_round_trip_and_ratio_blocks():
    cfg = C.parse(
        [
            "env=walker",
            "mode=concat",
            "model=debug",
            "env.num_envs=3",
            "env.context=9.81,1.5",
            "setting=specific",
        ]
    )
    assert C.from_dict(C.to_dict(cfg)) == cfg
    # 64 replayed steps per env step, B*T = 64, 3 envs -> 3 updates per iteration.
    assert cfg.block == (1, 3)
    odd = C.parse(["model=debug", "train.train_ratio=16", "env.num_envs=2"])
    assert odd.block == (2, 1)  # 1 update every 2 iterations


def test_help_lists_every_key_with_units_and_exit_codes():
    text = train_cli.help_text()
    for key in C.all_keys():
        if key not in C.PRESETS:
            assert f"  {key} " in text, key
    line = next(ln for ln in text.splitlines() if "train.checkpoint_every" in ln)
    assert "chunks" in line and "(not env steps)" in line
    assert "env steps per agent" in text and "2 bad input" in text
    assert "Very slow compile?" in text


@pytest.mark.parametrize(
    "argv, key",
    [
        (["steps=-5"], "train.steps"),
        (["train.checkpoint_every=0"], "train.checkpoint_every"),
        (["train.checkpoint_every=-1"], "train.checkpoint_every"),
        (["env.num_contexts=0"], "env.num_contexts"),
        (["devices=-1"], "devices"),
        (["model.horizon=0"], "model.horizon"),
        (["model.deter=0"], "model.deter"),
        (["model.hidden=0"], "model.hidden"),
        (["model.stoch=-2"], "model.stoch"),
        (["model.classes=0"], "model.classes"),
        (["model.enc_units=0"], "model.enc_units"),
        (["model.head_units=0"], "model.head_units"),
        (["model.bins=1"], "model.bins"),
        (["model.model_lr=0"], "model.model_lr"),
        (["model.actor_lr=-1e-4"], "model.actor_lr"),
        (["model.critic_lr=nan"], "model.critic_lr"),
        (["model.lam=1.5"], "model.lam"),
        (["model.actor_min_std=0.5", "model.actor_max_std=0.2"], "model.actor_max_std"),
        (["seeds=0,0"], "seeds"),
        (["setting=dual,dual"], "setting"),
        (["setting=dual", "env.context=9.8,0.5"], "env.context"),
        (["setting=experts", "env.context=9.8,0.5"], "env.context"),
        (["setting=specific", "env.context=9.8"], "env.context"),
        (["setting=specific", "env.context=-9.8,0.5"], "env.context"),
        (["env=walker", "env.dynamics=carl"], "env.dynamics"),
    ],
)
def test_every_range_is_checked_in_one_line_naming_the_key(argv, key):
    with pytest.raises(C.ConfigError) as e:
        C.parse(argv)
    msg = str(e.value)
    assert key in msg and "\n" not in msg, msg


def test_zero_steps_is_the_paper_budget_and_ranges_name_real_keys():
    assert C.parse(["steps=0"]).total_steps == 50_000
    assert C.parse(["setting=specific", "env.context=9.8,0.5"]).env.context == (
        9.8,
        0.5,
    )
    # Every range is a field's: a bad value of each ranged key is refused by its name.
    ranged = {k: f for k, f in C.leaf_fields().items() if f.metadata.get("check")}
    assert len(ranged) > 40 and set(ranged) <= set(C.all_keys())


def _no_jax(script, *args):
    """Run an entry script's main() in a fresh interpreter; fail if it imported jax."""
    code = (
        "import sys; sys.path.insert(0, '.'); import importlib; "
        f"m = importlib.import_module({script!r}); rc = m.main({list(args)!r}); "
        "assert 'jax' not in sys.modules, 'jax was imported'; sys.exit(rc)"
    )
    return subprocess.run(
        [sys.executable, "-c", code],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )


@pytest.mark.parametrize(
    "script, args, needle",
    [
        ("train", ["steps=-5"], "train.steps"),
        ("train", ["modle=crssm"], "did you mean 'mode'"),
        ("train", ["resume=/nonexistent/run"], "cannot resume"),
        ("eval", [], "usage"),
        ("eval", ["/nonexistent/run"], "is not a directory"),
        ("eval", [".", "episodes=0"], "episodes"),
        ("eval", ["report", "/nonexistent/eval.jsonl"], "no such file"),
        ("eval", ["report", ".", "reps=abc"], "reps='abc'"),
        ("dream", ["/nonexistent/run"], "is not a directory"),
        ("dream", [".", "columns=0"], "columns"),
        ("train", ["run_dir=/proc/mjx-x", "model=debug"], "cannot be written"),
        ("train", ["resume="], "names no run directory"),
        ("study", ["out=/proc/mjx-x"], "out /proc/mjx-x cannot be written"),
        ("study", ["run_dir=runs/x"], "is the block's to set"),
        ("eval", ["report", ".", "out=/proc/mjx-x"], "cannot be written"),
        ("eval", [".", "context=inferred", "infer_points=0"], "infer_points must be"),
    ],
)
def test_bad_input_exits_2_in_one_line_before_jax(script, args, needle):
    r = _no_jax(script, *args)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    if needle == "usage":  # eval.py with no arguments: its two usage lines
        assert lines[0].startswith("usage:") and len(lines) == 2, r.stderr
    else:
        assert len(lines) == 1 and needle in lines[0], r.stderr


def test_help_exits_0_before_jax():
    for script in ("train", "eval", "dream", "study"):
        r = _no_jax(script, "--help")
        assert r.returncode == 0 and "exit status" in r.stdout, (script, r.stderr)
    r = _no_jax("eval", "/nonexistent/run", "--help")  # help wherever it is asked
    assert r.returncode == 0 and "infer_points" in r.stdout, r.stderr
    r = _no_jax("eval", "--help")
    for key in ("seed=0", "episodes=50", "reps=2000", "tie=first", "out=report"):
        assert key in r.stdout, key


def test_help_into_a_closed_pipe_ends_quietly():
    # As `train.py --help | head -1`, with the reader gone before the first write.
    p = subprocess.Popen(
        [sys.executable, os.path.join(ROOT, "train.py"), "--help"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    p.stdout.close()
    err = p.stderr.read().decode()
    assert p.wait(timeout=60) == 0 and err == "", err


def test_xla_log_is_quiet_unless_the_user_set_it(monkeypatch):
    monkeypatch.delenv("TF_CPP_MIN_LOG_LEVEL", raising=False)
    common.quiet_xla_log()
    assert os.environ["TF_CPP_MIN_LOG_LEVEL"] == "3"
    monkeypatch.setenv("TF_CPP_MIN_LOG_LEVEL", "0")
    common.quiet_xla_log()
    assert os.environ["TF_CPP_MIN_LOG_LEVEL"] == "0"


def test_study_preset_keeps_the_algorithm_and_shrinks_sizes():
    """model=study: the small config's constants, smaller nets, train ratio 256."""
    small, study = C.parse([]), C.parse(["model=study"])
    assert study.train.train_ratio == 256 and study.ratio == 1  # one update per iter
    assert (study.train.batch, study.train.length) == (16, 64)
    assert study.model.deter < small.model.deter and study.model.bins == 255
    for k in ("free_bits", "horizon", "discount_horizon", "lam", "unimix"):
        assert getattr(study.model, k) == getattr(small.model, k), k


def test_help_lists_every_key():
    text = config_help.help_text()
    for key in ("env.obs", "model.deter", "train.train_ratio", "mode", "seeds"):
        assert key in text


def test_presets_are_overlays_of_the_defaults():
    # Each preset names only what it changes; the rest are the group's defaults.
    for group, presets in C.PRESETS.items():
        defaults = type(getattr(C.Config(), group))()
        for name, overlay in presets.items():
            got = getattr(C.parse([f"{group}={name}"]), group)
            for f in dataclasses.fields(defaults):
                want = overlay.get(f.name, getattr(defaults, f.name))
                assert getattr(got, f.name) == want, (group, name, f.name)
    cpu = C.parse(["model=cpu"])
    assert (cpu.model.deter, cpu.model.bins, cpu.model.critic_lr) == (64, 63, 3e-4)
    assert (cpu.model.head_layers, cpu.model.horizon) == (2, 15)  # defaults kept
    assert (cpu.train.batch, cpu.train.steps) == (8, 12_000)  # model= picks train=
    assert C.parse(["model=small"]).train == C.TrainConfig()
    # A model preset's train preset is named next to it, and every name exists.
    assert set(C.MODEL_TRAIN) == set(C.PRESETS["model"])
    assert set(C.MODEL_TRAIN.values()) <= set(C.PRESETS["train"])


def test_help_explains_every_key_and_the_choices():
    H = config_help
    text = H.help_text()
    # Every key has a meaning in its field's metadata and is listed with it.
    fields = C.leaf_fields()
    assert set(fields) == {
        k for k in C.all_keys() if k not in ("env", "model", "train")
    }
    for key, f in fields.items():
        assert len(f.metadata["help"]) > 5, key
        line = next(ln for ln in text.splitlines() if ln.startswith(f"  {key} "))
        assert f.metadata["help"] in line, key
    for choice in (*H.MODES, *C.SETTINGS, *H.ENVS, *H.OBS):
        assert f"  {choice} " in text, choice
    crssm = next(line for line in text.splitlines() if line.startswith("  crssm "))
    assert "GRU" in crssm and "continue" in crssm
    assert "model=cpu" in text and "also train=cpu" in text
    assert "[float32|bfloat16]" in text  # a Literal key lists its values


def test_did_you_mean_is_one_helper():
    assert C.did_you_mean("crsm", config_help.MODES) == "; did you mean 'crssm'?"
    assert C.did_you_mean("zzz", config_help.MODES) == ""


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["steps=99999999999999999999999"], "train.steps must be >= 0 and <= 1e+09"),
        (["seeds=99999999999999999999"], "seeds must be in [0, 4294967295]"),
        (["train.train_ratio=0.0000001"], "gives no update"),
        (["model=debug", "env.num_envs=100000000"], "the prefill needs 1600000000"),
        (["steps=5", "steps=6"], "train.steps is given twice"),
        ([f"run_dir={'x' * 5000}", "run_dir=y"], "run_dir is given twice ('xxx"),
    ],
)
def test_values_that_would_run_away_are_refused(argv, needle):
    with pytest.raises(C.ConfigError) as e:
        C.parse(argv)
    assert needle in str(e.value) and len(str(e.value)) < 300


def test_a_run_config_file_is_checked_key_by_key():
    base = C.to_dict(C.parse(["model=debug"]))
    assert C.from_dict(json.loads(json.dumps(base))) == C.parse(["model=debug"])
    cases = [
        ({}, "the config has no 'env'"),
        (base | {"seeds": "0"}, "seeds='0' is not a list"),
        (base | {"env": base["env"] | {"num_envs": "4"}}, "env.num_envs='4' is not"),
        (base | {"mode": "crsm"}, "mode='crsm' is not one of"),
        (
            base | {"model": base["model"] | {"detr": 3}},
            "unknown config key 'model.detr'",
        ),
        (base | {"train": base["train"] | {"batch": 0}}, "train.batch must be > 0"),
    ]
    for d, needle in cases:
        with pytest.raises(C.ConfigError, match=needle.replace("(", r"\(")):
            C.from_dict(d)
    # Every run config this repository ships still reads.
    for path in glob.glob(
        os.path.join(ROOT, "results", "**", "config.json"), recursive=True
    ):
        C.from_dict(json.load(open(path)))


def _fake_run(tmp_path, env_steps: int):
    """A run directory with config.json and a checkpoint whose metadata says env_steps."""
    import numpy as np

    from mjx_dreamer.run import checkpoint

    d = tmp_path / "run"
    d.mkdir()
    (d / "config.json").write_text(C.dumps(C.parse(["model=debug", f"run_dir={d}"])))
    meta = {"chunk": 3, "env_steps": env_steps}
    checkpoint.save_checkpoint(str(d), {"x": np.zeros(2)}, meta)
    return d


def test_resume_is_refused_for_what_would_lose_or_mix_runs(tmp_path):
    from mjx_dreamer.run import rundir

    d = _fake_run(tmp_path, 3000)
    for argv, needle in [
        ([f"resume={d}", "steps=1000"], "steps=1000 is below the 3000 env steps"),
        (["resume=", "steps=100"], "resume= names no run directory"),
        ([f"resume={d}", f"resume={tmp_path}"], "resume is given twice"),
        ([f"resume={d}", "model.deter=8"], "with resume= only"),
    ]:
        with pytest.raises(C.ConfigError, match=needle):
            rundir.resolve(argv)
    assert rundir.resolve([f"resume={d}", "steps=4000"]).train.steps == 4000
    with pytest.raises(C.ConfigError, match="already holds a run"):
        rundir.resolve(["model=debug", f"run_dir={d}"])


def test_a_bench_scripts_default_keys_yield_to_the_command_line():
    """bench/train.py defaults train.chunk_iters=8; a command line that sets it (as the
    documented commands do) must win rather than be refused as a key given twice."""
    sys.path.insert(0, ROOT)
    from bench.common import defaults_then

    argv = defaults_then(
        ["train.chunk_iters=8", "env=walker"], ["train.chunk_iters=48"]
    )
    assert argv == ["env=walker", "train.chunk_iters=48"]
    assert C.parse(argv).train.chunk_iters == 48
    with pytest.raises(C.ConfigError, match="given twice"):
        C.parse(["train.chunk_iters=8", "train.chunk_iters=48"])


def test_bench_rows_get_wall_ratios_and_peak_fractions_from_the_first_row():
    """bench/train.py writes its JSON after every row through with_ratios: each row's
    wall time is relative to the first, and TFLOP/s come from the first row's FLOPs."""
    sys.path.insert(0, ROOT)
    from bench.common import with_ratios

    first = {"chunk_seconds": 2.0, "update_flops": 1e12, "updates_per_s_total": 10.0}
    later = {"chunk_seconds": 5.0, "update_flops": None, "updates_per_s_total": 40.0}
    got = with_ratios([dict(first), dict(later)], (100.0, 50.0, 10.0))
    assert [r["wall_ratio_vs_1"] for r in got] == [1.0, 2.5]
    assert [r["tflops"] for r in got] == [10.0, 40.0]
    assert got[1]["fraction_of_bf16_peak"] == 0.4
    assert got[1]["fraction_of_fp32_peak"] == 4.0
    unknown = with_ratios([dict(first)], None)[0]
    assert unknown["tflops"] == 10.0 and "fraction_of_bf16_peak" not in unknown
    none = with_ratios([dict(later)], (1.0, 1.0, 1.0))[0]
    assert "tflops" not in none and none["wall_ratio_vs_1"] == 1.0
    trips = with_ratios([dict(first, update_flops_trips=3e12)], None)[0]
    assert trips["tflops"] == 30.0  # the trip-count FLOPs win over the cost analysis


def test_bench_share_speedup_is_against_running_one_after_the_other(tmp_path):
    """bench/share.py: k processes at once against k x one alone; its barrier returns
    only once the given number of processes is ready."""
    sys.path.insert(0, ROOT)
    from bench.common import wait_for_peers
    from bench.share import summarize

    base = {"agents": 10, "updates_per_chunk": 50}
    rows = summarize(
        [
            {**base, "procs": 1, "chunk_seconds": [2.0]},
            # mean 4 = 2 x 2: no gain
            {**base, "procs": 2, "chunk_seconds": [3.0, 5.0]},
            {**base, "procs": 3, "chunk_seconds": [3.0, 3.0, 3.0]},
        ]
    )
    assert [r["speedup_vs_sequential"] for r in rows] == [1.0, 1.0, 2.0]
    assert rows[1]["updates_per_s_total"] == 500 / 3 + 500 / 5
    folder = tmp_path / "barrier"
    with pytest.raises(TimeoutError, match="fewer than 2"):
        wait_for_peers(f"2:{folder}", timeout=0.3, poll=0.05)
    (folder / "ready-other").touch()  # a second process
    wait_for_peers(f"2:{folder}", timeout=0.3, poll=0.05)
