"""Training program: learning smoke, resume bit-exactness, batched == alone, NaN, CLI."""

import dataclasses
import json
import os
import socket
import subprocess
import sys
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import CHUNK, DEBUG_RUN, PREFILL, ROOT, run_cli

from mjx_dreamer import config as C
from mjx_dreamer.loop.train_loop import TERM_SUM, _episode_stats
from mjx_dreamer.run import agents, checkpoint, files, rundir, trainer

BASE = DEBUG_RUN  # prefill 15 + 64/4 = 31 iterations (124 steps); chunks of 10


def _train(tmp_path, name, extra):
    cfg = rundir.resolve(BASE + [f"run_dir={tmp_path / name}"] + extra)
    return trainer.train(cfg)


def _leaves(run_dir):
    stored = checkpoint.read_checkpoint(run_dir)
    return stored.leaves, stored.meta


@pytest.fixture
def full_run(debug_run):
    return debug_run


def test_run_dir_contents_and_metrics(full_run):
    names = set(os.listdir(full_run))
    assert {
        "config.json",
        "metrics.jsonl",
        checkpoint.CHECKPOINT,
        agents.AGENT_FILE,
    } <= names
    assert "tb" in names
    rows = files.read_jsonl(os.path.join(full_run, "metrics.jsonl"))
    assert [r["phase"] for r in rows] == ["prefill", "train", "train", "train"]
    assert rows[-1]["env_steps"] == PREFILL + 3 * CHUNK
    for r in rows[1:]:
        for k in ("wm/loss", "actor/loss", "critic/loss", "fps"):
            assert np.isfinite(r[k]), k
        assert len(r["per_agent"]["wm/loss"]) == 2
    # CartPole's reward (1 per step) has no terms: no env/reward_* metrics.
    assert not [k for r in rows for k in r if k.startswith(("env/reward_", TERM_SUM))]
    cfg = C.from_dict(json.load(open(os.path.join(full_run, "config.json"))))
    assert cfg.seeds == (0, 42) and cfg.mode == "crssm"
    # The checkpoint holds the 31 + 3 x 10 written replay rows, not the 2500-row ring.
    leaves, meta = _leaves(full_run)
    assert meta["rows"] == 61
    ring = cfg.capacity // cfg.env.num_envs
    assert ring == 2500 and not any(x.shape[1:2] == (ring,) for x in leaves.values())


def test_reward_terms_become_per_step_means_of_the_ended_episodes():
    # Three envs at one row: two episodes end, of lengths 10 and 2.
    state = SimpleNamespace(
        is_last=jnp.array([True, False, True]),
        ep_return=jnp.array([3.0, 9.0, 1.0]),
        t=jnp.array([10, 4, 2]),
        ep_reward_terms={"upright": jnp.array([5.0, 2.0, 1.5])},
    )
    ep = {k: float(v) for k, v in _episode_stats(state).items()}
    assert ep == {
        "episodes": 2,
        "return_sum": 4.0,
        "length_sum": 12,
        TERM_SUM + "upright": 6.5,
    }
    # A chunk of 2 blocks for 2 agents; agent 1 ended no episode.
    chunk = {k: np.array([[v, v], [0.0, 0.0]]) for k, v in ep.items()}
    means, lists = trainer._reduce(chunk)
    assert lists["env/reward_upright"] == [13.0 / 24.0, None]
    assert means["env/reward_upright"] == 13.0 / 24.0
    assert lists["env/return"] == [2.0, None]
    assert not [k for k in lists if k.startswith(TERM_SUM)]


def test_resume_is_bit_exact(full_run, tmp_path):
    part = _train(tmp_path, "part", [f"steps={PREFILL + CHUNK}", "seeds=0,42"])
    assert _leaves(part)[1]["chunk"] == 1
    cfg = rundir.resolve(
        [f"resume={part}", f"steps={PREFILL + 3 * CHUNK}", "progress=false"]
    )
    trainer.train(cfg)
    a, meta_a = _leaves(full_run)
    b, meta_b = _leaves(part)
    assert meta_a == meta_b
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=f"leaf {k}")
    rows = files.read_jsonl(os.path.join(part, "metrics.jsonl"))
    assert [r["env_steps"] for r in rows] == [PREFILL + i * CHUNK for i in range(4)]


@pytest.mark.slow  # an end-to-end check: pytest -m slow (CI runs it)
def test_agent_in_batch_equals_agent_alone(full_run, tmp_path):
    alone = _train(tmp_path, "alone", [f"steps={PREFILL + 3 * CHUNK}", "seeds=42"])
    batched, _ = _leaves(full_run)
    single, _ = _leaves(alone)
    # Agent 42 is index 1 of the batch; every leaf of the runner has the agent axis first.
    worst = 0.0
    for k in single:
        x, y = batched[k][1], single[k][0]
        if np.issubdtype(x.dtype, np.floating):
            worst = max(worst, float(np.max(np.abs(x - y), initial=0.0)))
        else:
            np.testing.assert_array_equal(x, y)
    assert worst < 1e-4, worst


@pytest.mark.slow  # an end-to-end check: pytest -m slow (CI runs it)
def test_sharded_run_equals_one_device_run(full_run, tmp_path):
    # conftest exposes 2 XLA host devices: the 2-agent full_run was split over them.
    assert files.read_jsonl(os.path.join(full_run, "metrics.jsonl"))[0]["devices"] == 2
    one = _train(
        tmp_path, "one", [f"steps={PREFILL + 3 * CHUNK}", "seeds=0,42", "devices=1"]
    )
    assert files.read_jsonl(os.path.join(one, "metrics.jsonl"))[0]["devices"] == 1
    _assert_same_checkpoint(full_run, one)


def _assert_same_checkpoint(run_a, run_b, atol=1e-4):
    a, meta_a = _leaves(run_a)
    b, meta_b = _leaves(run_b)
    assert meta_a == meta_b and a.keys() == b.keys()
    for k in a:
        if np.issubdtype(a[k].dtype, np.floating):
            np.testing.assert_allclose(a[k], b[k], atol=atol, err_msg=f"leaf {k}")
        else:
            np.testing.assert_array_equal(a[k], b[k], err_msg=f"leaf {k}")


@pytest.mark.slow  # an end-to-end check: pytest -m slow (CI runs it)
def test_two_processes_equal_one_process(full_run, tmp_path):
    # jax.distributed: 2 processes with one CPU device each train the 2 agents of
    # full_run (one process, 2 devices); only process 0 writes the run dir.
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = dict(os.environ, JAX_PLATFORMS="cpu", JAX_NUM_PROCESSES="2")
    env |= dict(JAX_COORDINATOR_ADDRESS=f"127.0.0.1:{port}")
    flags = [f for f in env["XLA_FLAGS"].split() if "device_count" not in f]
    env["XLA_FLAGS"] = " ".join(flags + ["--xla_force_host_platform_device_count=1"])
    run = tmp_path / "dist"
    cmd = [sys.executable, "train.py", *BASE, f"steps={PREFILL + 3 * CHUNK}"]
    cmd += ["seeds=0,42", f"run_dir={run}"]
    procs = [
        subprocess.Popen(
            cmd,
            cwd=ROOT,
            env=env | {"JAX_PROCESS_ID": str(i)},
            text=True,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
        )
        for i in range(2)
    ]
    outs = [p.communicate(timeout=600) for p in procs]
    for p, (_, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0, err[-2000:]
    rows = files.read_jsonl(os.path.join(run, "metrics.jsonl"))
    want = files.read_jsonl(os.path.join(full_run, "metrics.jsonl"))
    assert [r["env_steps"] for r in rows] == [r["env_steps"] for r in want]
    assert rows[0]["devices"] == 2
    _assert_same_checkpoint(full_run, run)


def test_planted_nan_stops_and_keeps_last_good_checkpoint(tmp_path, monkeypatch):
    build = trainer.make_program

    def poisoned(cfg, env):
        # After chunk 1 is checkpointed, chunk 2 starts from NaN parameters.
        program, calls = build(cfg, env), []

        def train_chunk(runner):
            calls.append(len(calls) + 1)
            if len(calls) == 2:
                nan = lambda x: x * np.nan if x.dtype.kind == "f" else x
                runner = runner._replace(agent=jax.tree.map(nan, runner.agent))
            return program.train_chunk(runner)

        return program._replace(train_chunk=train_chunk)

    monkeypatch.setattr(trainer, "make_program", poisoned)
    with pytest.raises(trainer.NonFiniteError, match="non-finite loss"):
        _train(tmp_path, "nan", [f"steps={PREFILL + 3 * CHUNK}", "seeds=0,42"])
    leaves, meta = _leaves(tmp_path / "nan")
    assert meta["chunk"] == 1
    assert all(np.isfinite(v).all() for v in leaves.values() if v.dtype.kind == "f")


def _cli(*args):
    return run_cli("train.py", *args, timeout=120)


def test_cli_errors_are_one_line(tmp_path):
    r = _cli("modle=crssm")
    assert r.returncode == 2 and "did you mean 'mode'" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    r = _cli("env=cartpole", "setting=specific", "env.context=-9.8,0.5")
    assert r.returncode == 2 and "non-physical context" in r.stderr
    for resume in (tmp_path, tmp_path / "missing"):  # no config.json / no such dir
        r = _cli(f"resume={resume}")
        assert r.returncode == 2 and "cannot resume" in r.stderr, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / checkpoint.CHECKPOINT).write_bytes(b"a run")
    r = _cli(f"run_dir={tmp_path / 'old'}", "model=debug")
    assert r.returncode == 2 and "already holds a run" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert (tmp_path / "old" / checkpoint.CHECKPOINT).read_bytes() == b"a run"
    for bad in ("steps=-5", "train.checkpoint_every=0", "seeds=0,0"):
        r = _cli(f"run_dir={tmp_path / 'new'}", "model=debug", bad)
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
        assert not (tmp_path / "new").exists()  # nothing written for refused input
    r = _cli("--help")
    assert r.returncode == 0 and "model.deter" in r.stdout


def test_damaged_checkpoint_is_refused_before_building_and_keeps_config(
    full_run, tmp_path, monkeypatch
):
    import shutil

    broken = tmp_path / "broken"
    shutil.copytree(full_run, broken)
    before = (broken / "config.json").read_bytes()
    path = broken / checkpoint.CHECKPOINT
    size = path.stat().st_size
    with open(path, "r+b") as f:  # flip bytes in place, deep in the weights
        f.seek(size // 2)
        chunk = f.read(8)
        f.seek(size // 2)
        f.write(bytes(b ^ 0xFF for b in chunk))
    assert path.stat().st_size == size

    def built(*a, **k):
        raise AssertionError("the program was built before the checksum was checked")

    monkeypatch.setattr(trainer, "make_program", built)
    with pytest.raises(files.CheckpointError, match="corrupt checkpoint .*sha256"):
        rundir.resolve([f"resume={broken}", "steps=100000", "progress=false"])
    assert (broken / "config.json").read_bytes() == before
    monkeypatch.undo()
    r = _cli(f"resume={broken}", "steps=100000")
    assert r.returncode == 2 and "corrupt checkpoint" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert (broken / "config.json").read_bytes() == before


def test_corrupt_checkpoint_is_a_clear_error(full_run, tmp_path):
    import shutil

    broken = tmp_path / "broken"
    shutil.copytree(full_run, broken)
    with open(broken / checkpoint.CHECKPOINT, "r+b") as f:
        f.truncate(1000)
    with pytest.raises(files.CheckpointError, match="corrupt checkpoint"):
        rundir.resolve([f"resume={broken}", "progress=false"])
    os.remove(broken / checkpoint.CHECKPOINT)
    with pytest.raises(C.ConfigError, match="cannot resume: no checkpoint"):
        rundir.resolve([f"resume={broken}", "progress=false"])
    cfg = rundir.resolve([f"run_dir={broken}", "progress=false"])
    with pytest.raises(files.CheckpointError, match="no checkpoint"):
        trainer.train(dataclasses.replace(cfg, resume=str(broken)))
    assert jax.devices()[0].platform == "cpu"
