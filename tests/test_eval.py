"""Evaluation: reproducible, atomic eval.jsonl, clear errors on bad checkpoints."""

import json
import os

import jax
import numpy as np
import pytest
from conftest import CHUNK, PREFILL, run_cli

from mjx_dreamer.run import agents, checkpoint, evaluation, files


@pytest.fixture
def run_dir(debug_run):
    return debug_run  # conftest: a 2-agent debug cRSSM run (setting=dual)


def _rows(d):
    return files.read_jsonl(os.path.join(d, evaluation.EVAL_FILE))


def test_grid_eval_rows_and_reproducibility(run_dir):
    # episodes=2 throughout this file: the grid program compiles once per episode count.
    info = evaluation.evaluate_run(run_dir, episodes=2, seed=7)
    assert (info["agents"], info["contexts"]) == (2, 84)
    rows = _rows(run_dir)
    agents = [r for r in rows if r["policy"] == "sampled"]
    random = [r for r in rows if r["policy"] == "random"]
    assert len(agents) == 2 * 84 and len(random) == 5 * 20
    assert {r["seed"] for r in agents} == {0, 42}
    assert sorted({r["context_index"] for r in agents}) == list(range(84))
    for r in agents:
        assert (
            len(r["returns"]) == 2 and r["mode"] == "crssm" and r["setting"] == "dual"
        )
        # CartPole: reward 1 per step, so the return equals the episode length.
        assert r["returns"] == [float(x) for x in r["lengths"]]
        assert 1 <= min(r["lengths"]) and max(r["lengths"]) <= 500
    # A second evaluation with the same key replaces the file with identical numbers.
    evaluation.evaluate_run(run_dir, episodes=2, seed=7)
    assert _rows(run_dir) == rows
    # A different key gives different episodes.
    evaluation.evaluate_run(run_dir, episodes=2, seed=8)
    assert _rows(run_dir) != rows


def test_killed_evaluation_leaves_the_old_file_and_no_partial(run_dir, monkeypatch):
    evaluation.evaluate_run(run_dir, episodes=2, random_baseline=False)
    before = open(os.path.join(run_dir, evaluation.EVAL_FILE)).read()

    def die(*a, **k):
        raise KeyboardInterrupt  # as if killed while the new file was being moved in

    monkeypatch.setattr(os, "replace", die)
    with pytest.raises(KeyboardInterrupt):
        evaluation.evaluate_run(run_dir, episodes=2, random_baseline=False, seed=9)
    monkeypatch.undo()
    assert open(os.path.join(run_dir, evaluation.EVAL_FILE)).read() == before
    assert not [f for f in os.listdir(run_dir) if f.startswith(".eval.jsonl")]


def _eval_cli(*args):
    return run_cli("eval.py", *args)


def test_missing_and_corrupt_checkpoints_are_one_line_errors(run_dir, tmp_path):
    r = _eval_cli(str(tmp_path / "nope"))
    assert r.returncode == 2 and "is not a directory" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    r = _eval_cli(str(tmp_path))
    assert r.returncode == 2 and "no config.json" in r.stderr
    import shutil

    broken = tmp_path / "broken"
    shutil.copytree(run_dir, broken)
    for name in (agents.AGENT_FILE, checkpoint.CHECKPOINT):
        with open(broken / name, "wb") as f:
            f.write(b"\x00garbage")
    r = _eval_cli(str(broken), "episodes=1")
    assert r.returncode == 2 and "corrupt checkpoint" in r.stderr, r.stderr
    assert agents.AGENT_FILE in r.stderr  # a damaged agent file is not skipped over
    assert len(r.stderr.strip().splitlines()) == 1
    os.remove(broken / agents.AGENT_FILE)  # an older run: the checkpoint is read
    r = _eval_cli(str(broken), "episodes=1")
    assert r.returncode == 2 and "corrupt checkpoint" in r.stderr, r.stderr
    assert checkpoint.CHECKPOINT in r.stderr and len(r.stderr.strip().splitlines()) == 1
    os.remove(broken / checkpoint.CHECKPOINT)
    r = _eval_cli(str(broken))
    assert r.returncode == 2 and "no checkpoint" in r.stderr
    r = _eval_cli(str(run_dir), "episdes=3")
    assert r.returncode == 2 and "did you mean 'episodes'" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    r = _eval_cli(str(run_dir), "random=maybe")
    assert r.returncode == 2 and "not a bool" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr


@pytest.mark.slow  # an end-to-end check: pytest -m slow (CI runs it)
def test_random_rows_are_the_same_whatever_the_run(run_dir, tmp_path):
    # The baseline's rows: seeds 0,42,1337,13,71 at the 20 expert contexts, on one
    # device, so a run with other seeds, agents or devices writes the same rows.
    import shutil

    from mjx_dreamer import config as C

    evaluation.evaluate_run(run_dir, episodes=2, seed=3)
    rnd = [r for r in _rows(run_dir) if r["policy"] == "random"]
    assert {r["seed"] for r in rnd} == set(C.RANDOM_SEEDS)
    assert len({tuple(r["context"]) for r in rnd}) == 20 == len(rnd) // 5
    other = tmp_path / "other"
    shutil.copytree(run_dir, other)
    cfg = json.loads((other / "config.json").read_text())
    cfg["devices"] = 1  # the agents are no longer split over the 2 devices
    (other / "config.json").write_text(json.dumps(cfg))
    evaluation.evaluate_run(str(other), episodes=2, seed=3)
    assert [r for r in _rows(other) if r["policy"] == "random"] == rnd


@pytest.mark.slow  # an end-to-end check: pytest -m slow (CI runs it)
def test_deterministic_policy_option(run_dir):
    evaluation.evaluate_run(
        run_dir, episodes=2, deterministic=True, random_baseline=False
    )
    rows = _rows(run_dir)
    assert {r["policy"] for r in rows} == {"deterministic"}
    assert all(np.isfinite(r["mean"]) for r in rows)
    json.dumps(rows)


def test_expert_set_is_twenty_contexts_per_seed():
    import envs
    from mjx_dreamer import config as C
    from mjx_dreamer.config.specs import agent_specs

    cfg = C.parse(
        ["env=walker", "mode=hidden", "setting=experts", "seeds=0,42,1337,13,71"]
    )
    space = envs.context_space("walker")
    specs = agent_specs(cfg, space)
    assert len(specs) == 100 and {s.setting for s in specs} == {"specific"}
    contexts = {s.context for s in specs}
    assert len(contexts) == 20 and (9.81, 1.0) in contexts and (17.64, 0.3) in contexts
    assert [s.seed for s in specs[:20]] == [0] * 20


@pytest.mark.slow  # an end-to-end check: pytest -m slow (CI runs it)
def test_sharded_evaluation_equals_one_device(run_dir):
    from mjx_dreamer.loop.evaluate import make_evaluate

    run = agents.load_run(run_dir)
    assert run.mesh is not None and run.mesh.size == 2  # conftest: 2 devices
    grid = np.asarray(run.env.contexts.grid()[0][:6], np.float32)
    contexts = np.broadcast_to(grid, (2, *grid.shape))
    keys = np.stack([np.asarray(jax.random.PRNGKey(s)) for s in (3, 4)])
    outs = [
        jax.device_get(
            make_evaluate(run.env, run.agent, 2, steps=60, mesh=mesh)(
                run.params, contexts, keys
            )
        )
        for mesh in (run.mesh, None)
    ]
    np.testing.assert_array_equal(outs[0].lengths, outs[1].lengths)
    np.testing.assert_allclose(outs[0].returns, outs[1].returns, atol=1e-5)
    assert outs[0].lengths.shape == (2, 6, 2)


def test_evaluation_reads_only_the_agent_file(run_dir, tmp_path, monkeypatch):
    import shutil

    from mjx_dreamer.loop import train_loop

    ckpt = os.path.getsize(os.path.join(run_dir, checkpoint.CHECKPOINT))
    agent = os.path.getsize(os.path.join(run_dir, agents.AGENT_FILE))
    # No optimiser moments, slow critic, replay or env states: a third or less.
    assert agent < ckpt / 3, (agent, ckpt)
    evaluation.evaluate_run(run_dir, episodes=2, seed=5)
    want = _rows(run_dir)
    only = tmp_path / "only-agent"
    shutil.copytree(run_dir, only)
    os.remove(only / checkpoint.CHECKPOINT)

    def no_trainer(*a, **k):
        raise AssertionError("evaluation built the training program")

    monkeypatch.setattr(train_loop, "make_program", no_trainer)
    evaluation.evaluate_run(str(only), episodes=2, seed=5)
    assert _rows(only) == want


def test_run_without_an_agent_file_loads_from_its_checkpoint(run_dir, tmp_path):
    import shutil

    old = tmp_path / "old"
    shutil.copytree(run_dir, old)
    os.remove(old / agents.AGENT_FILE)  # as written before the agent file existed
    a, b = agents.load_run(run_dir), agents.load_run(str(old))
    assert a.meta["env_steps"] == b.meta["env_steps"] == PREFILL + 3 * CHUNK
    # The checkpoint's agent is the one the agent file holds (written at one save).
    for x, y in zip(jax.tree.leaves(a.params), jax.tree.leaves(b.params), strict=True):
        np.testing.assert_array_equal(x, y)
