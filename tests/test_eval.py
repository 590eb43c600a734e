"""Evaluation: reproducible, atomic eval.jsonl, clear errors on bad checkpoints."""

import json
import os

import jax
import numpy as np
import pytest
from conftest import run_cli

from mjx_dreamer import eval_run, io, trainer


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("eval") / "run"
    cfg = trainer.resolve(
        [
            "env=cartpole",
            "model=debug",
            "mode=crssm",
            "setting=single_1",
            "seeds=0,42",
            "train.chunk_iters=10",
            "steps=164",
            "progress=false",
            f"run_dir={d}",
        ]
    )
    return trainer.train(cfg)


def _rows(d):
    return io.read_jsonl(os.path.join(d, eval_run.EVAL_FILE))


def test_grid_eval_rows_and_reproducibility(run_dir):
    info = eval_run.evaluate_run(run_dir, episodes=3, seed=7)
    assert (info["agents"], info["contexts"]) == (2, 84)
    rows = _rows(run_dir)
    agents = [r for r in rows if r["policy"] == "sampled"]
    random = [r for r in rows if r["policy"] == "random"]
    assert len(agents) == 2 * 84 and len(random) == 2 * (84 + 20)
    assert {r["seed"] for r in agents} == {0, 42}
    assert sorted({r["context_index"] for r in agents}) == list(range(84))
    for r in agents:
        assert (
            len(r["returns"]) == 3
            and r["mode"] == "crssm"
            and r["setting"] == "single_1"
        )
        # CartPole: reward 1 per step, so the return equals the episode length.
        assert r["returns"] == [float(x) for x in r["lengths"]]
        assert 1 <= min(r["lengths"]) and max(r["lengths"]) <= 500
    # A second evaluation with the same key replaces the file with identical numbers.
    eval_run.evaluate_run(run_dir, episodes=3, seed=7)
    assert _rows(run_dir) == rows
    # A different key gives different episodes.
    eval_run.evaluate_run(run_dir, episodes=3, seed=8)
    assert _rows(run_dir) != rows


def test_killed_evaluation_leaves_the_old_file_and_no_partial(run_dir, monkeypatch):
    eval_run.evaluate_run(run_dir, episodes=2, random_baseline=False)
    before = open(os.path.join(run_dir, eval_run.EVAL_FILE)).read()

    def die(*a, **k):
        raise KeyboardInterrupt  # as if killed while the new file was being moved in

    monkeypatch.setattr(os, "replace", die)
    with pytest.raises(KeyboardInterrupt):
        eval_run.evaluate_run(run_dir, episodes=3, random_baseline=False)
    monkeypatch.undo()
    assert open(os.path.join(run_dir, eval_run.EVAL_FILE)).read() == before
    assert not [f for f in os.listdir(run_dir) if f.startswith(".eval.jsonl")]


def _eval_cli(*args):
    return run_cli("eval.py", *args)


def test_missing_and_corrupt_checkpoints_are_one_line_errors(run_dir, tmp_path):
    r = _eval_cli(str(tmp_path / "nope"))
    assert r.returncode == 1 and "no config.json" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    import shutil

    broken = tmp_path / "broken"
    shutil.copytree(run_dir, broken)
    with open(broken / io.CHECKPOINT, "wb") as f:
        f.write(b"\x00garbage")
    r = _eval_cli(str(broken), "episodes=1")
    assert r.returncode == 1 and "corrupt checkpoint" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    os.remove(broken / io.CHECKPOINT)
    r = _eval_cli(str(broken))
    assert r.returncode == 1 and "no checkpoint" in r.stderr
    r = _eval_cli(str(run_dir), "episdes=3")
    assert r.returncode == 2 and "did you mean 'episodes'" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    r = _eval_cli(str(run_dir), "random=maybe")
    assert r.returncode == 2 and "not a bool" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_deterministic_policy_option(run_dir):
    eval_run.evaluate_run(
        run_dir, episodes=2, deterministic=True, random_baseline=False
    )
    rows = _rows(run_dir)
    assert {r["policy"] for r in rows} == {"deterministic"}
    assert all(np.isfinite(r["mean"]) for r in rows)
    json.dumps(rows)


def test_expert_set_is_twenty_contexts_per_seed():
    import envs
    from mjx_dreamer import config as C
    from mjx_dreamer.train_loop import agent_specs

    cfg = C.parse(
        ["env=walker", "mode=hidden", "setting=experts", "seeds=0,42,1337,13,71"]
    )
    space = envs.context_space("walker")
    specs = agent_specs(cfg, space)
    assert len(specs) == 100 and {s.setting for s in specs} == {"specific"}
    contexts = {s.context for s in specs}
    assert len(contexts) == 20 and (9.81, 1.0) in contexts and (17.64, 0.3) in contexts
    assert [s.seed for s in specs[:20]] == [0] * 20


def test_sharded_evaluation_equals_one_device(run_dir):
    from mjx_dreamer.evaluate import make_evaluate

    cfg, env, program, runner, _ = eval_run.load_run(run_dir)
    assert program.mesh is not None and program.mesh.size == 2  # conftest: 2 devices
    grid = np.asarray(env.contexts.grid()[0][:6], np.float32)
    contexts = np.broadcast_to(grid, (2, *grid.shape))
    keys = np.stack([np.asarray(jax.random.PRNGKey(s)) for s in (3, 4)])
    outs = [
        jax.device_get(
            make_evaluate(env, program.agent, 2, steps=60, mesh=mesh)(
                runner.agent, contexts, keys
            )
        )
        for mesh in (program.mesh, None)
    ]
    np.testing.assert_array_equal(outs[0].lengths, outs[1].lengths)
    np.testing.assert_allclose(outs[0].returns, outs[1].returns, atol=1e-5)
    assert outs[0].lengths.shape == (2, 6, 2)
