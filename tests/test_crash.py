"""Crash consistency: a run killed (SIGKILL) at each of its writes in turn, then the next
command: it continues to the bits of an uninterrupted run, or refuses with one line, and
never loses a finished result or rewrites config.json on a refusal.

The kill comes from the fault points of run/files.py (MJX_DREAMER_FAULT=<point>[#n]).
Two points run in the README's test command; the sweep over every write is -m slow.
"""

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import CACHE, CHUNK, DEBUG_RUN, PREFILL, ROOT, run_cli

from mjx_dreamer.run import checkpoint, files

STEPS = PREFILL + 3 * CHUNK  # prefill, then three chunks, a checkpoint after each
KILLED = -9


def _env(fault: str | None = None) -> dict:
    env = {**os.environ, "MJX_DREAMER_CACHE": CACHE}
    env.pop("MJX_DREAMER_FAULT", None)
    if fault:
        env["MJX_DREAMER_FAULT"] = fault
    return env


def _train(run_dir, *args, fault=None):
    return run_cli(
        "train.py",
        *DEBUG_RUN,
        "seeds=0,42",
        f"steps={STEPS}",
        f"run_dir={run_dir}",
        *args,
        env=_env(fault),
        timeout=900,
    )


def _resume(run_dir, fault=None):
    return run_cli(
        "train.py", f"resume={run_dir}", f"steps={STEPS}", env=_env(fault), timeout=900
    )


def _arrays(run_dir, name=checkpoint.CHECKPOINT) -> list[np.ndarray]:
    stored = checkpoint.read_checkpoint(str(run_dir), name)
    return [stored.leaves[k] for k in sorted(stored.leaves)]


def _metrics(run_dir) -> list[dict]:
    rows = files.read_jsonl(os.path.join(run_dir, "metrics.jsonl"))
    return [{k: v for k, v in r.items() if k not in ("time", "fps")} for r in rows]


@pytest.fixture
def whole(debug_run):
    """The uninterrupted run every interrupted one must end up equal to: conftest's
    shared run (the same config, trained in-process)."""
    return debug_run


def _same_run(a, b) -> None:
    for name in (checkpoint.CHECKPOINT, checkpoint.AGENT_FILE):
        xa, xb = _arrays(a, name), _arrays(b, name)
        assert len(xa) == len(xb) > 0
        for u, v in zip(xa, xb, strict=True):
            np.testing.assert_array_equal(u, v)
    assert _metrics(a) == _metrics(b)


def _kill_then_finish(whole, tmp_path, fault):
    """Train with a fault, then resume (or start again where nothing was saved)."""
    d = tmp_path / "run"
    r = _train(d, fault=fault)
    assert r.returncode == KILLED, (fault, r.returncode, r.stderr[-2000:])
    config = (d / "config.json").read_bytes() if (d / "config.json").exists() else None
    if (d / checkpoint.CHECKPOINT).exists():
        again = _resume(d)
    else:  # killed before the first checkpoint: the same command starts again
        again = _train(d)
    if again.returncode == 2:  # a refusal: one line, and the run as it was
        assert len(again.stderr.strip().splitlines()) == 1, again.stderr
        assert config == (d / "config.json").read_bytes()
        pytest.fail(f"{fault}: resume refused: {again.stderr.strip()}")
    assert again.returncode == 0, (fault, again.stderr[-2000:])
    _same_run(whole, d)
    return d, again


def test_killed_mid_metrics_line_resumes_to_the_same_bits(whole, tmp_path):
    d, again = _kill_then_finish(whole, tmp_path, "metrics.jsonl:half#3")
    assert "dropped a torn last line" in again.stderr


def test_killed_with_the_checkpoint_half_replaced_resumes(whole, tmp_path):
    _kill_then_finish(whole, tmp_path, "checkpoint.msgpack:written#2")
    assert not files.temporaries(str(tmp_path / "run" / checkpoint.CHECKPOINT))


@pytest.mark.slow  # a run per write point: pytest -m slow (CI runs it)
@pytest.mark.parametrize(
    "fault",
    [
        "config.json:written",
        "metrics.jsonl:half",  # the prefill's line: no checkpoint yet
        "checkpoint.msgpack:written",
        "checkpoint.msgpack:renamed",
        "agent.msgpack:written#2",
        "agent.msgpack:renamed#3",
        "checkpoint.msgpack:renamed#3",
        "metrics.jsonl:half#4",
        "tb:written#2",
    ],
)
def test_every_training_write_point(whole, tmp_path, fault):
    _kill_then_finish(whole, tmp_path, fault)


@pytest.mark.slow  # evaluates twice: pytest -m slow (CI runs it)
@pytest.mark.parametrize("fault", ["eval.jsonl:written", "eval.jsonl:renamed"])
def test_a_killed_evaluation_keeps_the_finished_one(whole, tmp_path, fault):
    d = tmp_path / "run"
    shutil.copytree(whole, d)
    args = (str(d), "episodes=2")
    first = run_cli("eval.py", *args, env=_env(), timeout=900)
    assert first.returncode == 0, first.stderr[-2000:]
    done = (d / "eval.jsonl").read_bytes()
    killed = run_cli("eval.py", *args, "seed=1", env=_env(fault), timeout=900)
    assert killed.returncode == KILLED
    left = (d / "eval.jsonl").read_bytes()
    # written: the old file stays whole; renamed: the new one is whole
    assert left == done or fault.endswith("renamed")
    assert all(json.loads(x) for x in left.splitlines())
    again = run_cli("eval.py", *args, env=_env(), timeout=900)
    assert again.returncode == 0 and (d / "eval.jsonl").read_bytes() == done


@pytest.mark.slow  # trains while another command waits: pytest -m slow (CI runs it)
def test_sigterm_says_where_it_stopped_and_a_second_writer_is_refused(whole, tmp_path):
    d = tmp_path / "run"
    shutil.copytree(whole, d)
    cmd = [sys.executable, os.path.join(ROOT, "train.py"), f"resume={d}", "steps=3000"]
    p = subprocess.Popen(cmd, cwd=ROOT, env=_env(), stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 600
    while len(_metrics(d)) <= len(_metrics(whole)) and time.time() < deadline:
        time.sleep(0.5)  # until the resumed run has logged a chunk
    second = _resume(d)  # the run directory is in use
    assert second.returncode == 2 and "in use by process" in second.stderr
    assert str(p.pid) in second.stderr
    p.send_signal(signal.SIGTERM)
    err = p.stderr.read()
    assert p.wait(timeout=120) == 143, err
    line = err.strip().splitlines()[-1]
    assert "stopped by SIGTERM at env step" in line and f"resume={d}" in line
    again = run_cli(
        "train.py", f"resume={d}", f"steps={STEPS + 2 * CHUNK}", env=_env(), timeout=900
    )
    assert again.returncode == 0, again.stderr[-2000:]


@pytest.mark.slow  # a debug study slice: pytest -m slow (CI runs it)
def test_a_study_killed_writing_its_log_keeps_the_finished_program(tmp_path):
    out = tmp_path / "block"
    args = ["seeds=1", "episodes=2", "model=debug", "steps=900", f"out={out}"]
    args += ["settings=single_1", "programs=crssm"]
    env = _env("study.json:written")
    killed = run_cli("study.py", *args, env=env, timeout=1800)
    assert killed.returncode == KILLED, killed.stderr[-2000:]
    evaluated = (out / "crssm-single_1" / "eval.jsonl").read_bytes()
    assert not (out / "study.json").exists()
    again = run_cli("study.py", *args, env=_env(), timeout=900)
    assert again.returncode == 0, again.stderr[-2000:]
    assert "evaluated already" in again.stdout  # nothing trained or evaluated again
    assert (out / "crssm-single_1" / "eval.jsonl").read_bytes() == evaluated
    rec = json.load(open(out / "study.json"))["programs"]["crssm-single_1"]
    assert rec["agents"] == 1 and len(rec["convergence"]) == 1
    assert (out / "report" / "claims.md").exists()
