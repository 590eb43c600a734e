"""Host loop: run jitted chunks, log metrics, checkpoint, resume, stop on NaN."""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import time

import jax
import numpy as np

from mjx_dreamer import config as C
from mjx_dreamer.config import iters_per_chunk, num_chunks
from mjx_dreamer.loop import sharding
from mjx_dreamer.loop.train_loop import TERM_SUM, make_program
from mjx_dreamer.run import agents, checkpoint, files, lock, rundir
from mjx_dreamer.run.agents import training_pools

EP_KEYS = ("episodes", "return_sum", "length_sum")


class NonFiniteError(RuntimeError):
    """A NaN/Inf loss stopped the run (the last good checkpoint is kept)."""


class Stopped(RuntimeError):
    """SIGTERM or SIGINT stopped the run between chunks' writes (one-line message)."""


@contextlib.contextmanager
def _stop_on_signals():
    """SIGTERM / SIGINT raise Stopped in the training loop (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def stop(signum, frame):
        raise Stopped(signal.Signals(signum).name)

    old = {s: signal.signal(s, stop) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def _reduce(metrics: dict) -> tuple[dict, dict]:
    """Chunk metrics (leaves [G, blocks]) -> (means over agents, per-agent lists)."""
    m = sharding.to_host(metrics)
    sums = {k for k in m if k in EP_KEYS or k.startswith(TERM_SUM)}
    per_agent = {k: np.asarray(v).mean(axis=1) for k, v in m.items() if k not in sums}
    if "episodes" in m:  # episode sums over the chunk's blocks, per agent
        eps, ret, length = (np.asarray(m[k]).sum(axis=1) for k in EP_KEYS)
        with np.errstate(invalid="ignore", divide="ignore"):
            per_agent["env/return"] = np.where(eps > 0, ret / eps, np.nan)
            per_agent["env/length"] = np.where(eps > 0, length / eps, np.nan)
            # Each reward term's mean per step over the steps of those episodes.
            for k in sorted(sums - set(EP_KEYS)):
                term = np.asarray(m[k]).sum(axis=1)
                name = "env/reward_" + k.removeprefix(TERM_SUM)
                per_agent[name] = np.where(length > 0, term / length, np.nan)
        per_agent["env/episodes"] = eps.astype(np.float64)
    means = {
        k: float(np.nanmean(v)) if np.isfinite(v).any() else None
        for k, v in per_agent.items()
    }
    lists = {
        k: [None if not np.isfinite(x) else float(x) for x in v]
        for k, v in per_agent.items()
    }
    return means, lists


def _check_finite(lists: dict, chunk: int, env_steps: int, last_good: int | None):
    for k, vals in lists.items():
        if k.startswith("env/"):
            continue
        bad = [i for i, v in enumerate(vals) if v is None]
        if bad:
            where = (
                f"last good checkpoint at env step {last_good}"
                if last_good is not None
                else "no checkpoint was written"
            )
            raise NonFiniteError(
                f"non-finite loss {k} in chunk {chunk} (env step {env_steps}, agent {bad[0]}); "
                f"run stopped, {where}"
            )


def _tensorboard(run_dir: str):
    try:
        from tensorboardX import SummaryWriter
    except ImportError:  # optional on machines without it (e.g. the GPU image)
        return None
    return SummaryWriter(os.path.join(run_dir, "tb"))


def _progress(cfg: C.Config, start: int):
    if not cfg.progress:
        return None
    from tqdm import tqdm

    return tqdm(
        total=cfg.total_steps,
        initial=start,
        unit="step",
        dynamic_ncols=True,
        desc=f"{cfg.env.name}/{cfg.mode}",
        file=sys.stderr,
    )


def train(cfg: C.Config) -> str:
    """Train every agent of cfg to cfg.total_steps env steps, holding the run
    directory's lock; returns the run dir."""
    run_dir = cfg.run_dir or rundir.default_run_dir(cfg)
    with lock.locked(run_dir, "training run", enabled=sharding.is_main()):
        return _train(cfg, run_dir)


def _train(cfg: C.Config, run_dir: str) -> str:
    if not cfg.resume and os.path.exists(os.path.join(run_dir, checkpoint.CHECKPOINT)):
        # A fresh run would append to its metrics and replace its checkpoint.
        raise C.ConfigError(
            f"run_dir={run_dir} already holds a run: pass resume={run_dir} to continue "
            "it, or choose another run_dir"
        )
    # Read and verify the checkpoint before anything is built or compiled.
    stored = checkpoint.read_checkpoint(run_dir) if cfg.resume else None
    env = agents.make_env(cfg)
    program = make_program(cfg, env)
    keys, pools = training_pools(cfg, env)
    main = sharding.is_main()  # with several processes only process 0 writes
    log = files.JsonlWriter(os.path.join(run_dir, "metrics.jsonl"), enabled=main)
    if cfg.resume:
        template = jax.eval_shape(program.init, keys, pools)
        runner, meta = checkpoint.load_runner(run_dir, template, stored)
        stored = None  # the runner holds the arrays now
        if meta["env_steps"] > cfg.total_steps:
            raise C.ConfigError(
                f"steps={cfg.total_steps} is below the {meta['env_steps']} env steps "
                f"{run_dir} has trained: resume only continues a run"
            )
        # The log is cut back to the checkpoint (a torn last line mended) before
        # config.json changes: a log it cannot mend leaves the run as it was.
        for note in log.resume_to("env_steps", meta["env_steps"]):
            print(f"note: {note}", file=sys.stderr)
    sharding.sync("run_dir checked")  # before process 0 writes into it
    if main:  # only now: refused input (and a failed resume) leave the dir as it was
        os.makedirs(run_dir, exist_ok=True)
        if not cfg.resume:  # a fresh run in a dir without a checkpoint starts clean:
            _clear_unsaved(run_dir)  # what a run killed before its first one left
        files.atomic_write(os.path.join(run_dir, "config.json"), C.dumps(cfg).encode())
    n, per_chunk = cfg.env.num_envs, iters_per_chunk(cfg) * cfg.env.num_envs
    total_chunks = num_chunks(cfg)

    if cfg.resume:
        chunk, env_steps = meta["chunk"], meta["env_steps"]
    else:
        runner = program.init(keys, pools)
        t0 = time.time()
        runner, ep = program.prefill(runner)
        chunk, env_steps = 0, cfg.prefill_iters * n
        means, lists = _reduce({k: v[:, None] for k, v in ep.items()})
        log.write(
            {
                "chunk": 0,
                "phase": "prefill",
                "env_steps": env_steps,
                "devices": program.devices,
                "time": time.time() - t0,
                **means,
            }
        )
        agents.save(run_dir, runner, {"chunk": 0, "env_steps": env_steps})
    last_good = env_steps
    tb, bar = (
        (_tensorboard(run_dir), _progress(cfg, env_steps)) if main else (None,) * 2
    )
    try:
        with _stop_on_signals():
            while chunk < total_chunks:
                t0 = time.time()
                runner, metrics = program.train_chunk(runner)
                means, lists = _reduce(metrics)
                dt = time.time() - t0
                chunk, env_steps = chunk + 1, env_steps + per_chunk
                _check_finite(lists, chunk, env_steps, last_good)
                fps = per_chunk * keys.shape[0] / dt
                log.write(
                    {
                        "chunk": chunk,
                        "phase": "train",
                        "env_steps": env_steps,
                        "time": dt,
                        "fps": fps,
                        **means,
                        "per_agent": lists,
                    }
                )
                if tb is not None:
                    for k, v in means.items():
                        if v is not None:
                            tb.add_scalar(k, v, env_steps)
                    tb.add_scalar("env/fps", fps, env_steps)
                    files.fault("tb:written")
                if chunk % cfg.train.checkpoint_every == 0 or chunk == total_chunks:
                    agents.save(
                        run_dir, runner, {"chunk": chunk, "env_steps": env_steps}
                    )
                    last_good = env_steps
                if bar is not None:
                    bar.update(per_chunk)
                    bar.set_postfix(
                        fps=f"{fps:.0f}",
                        ret=_fmt(means.get("env/return")),
                        wm=_fmt(means.get("wm/loss")),
                        actor=_fmt(means.get("actor/loss")),
                    )
    except Stopped as e:
        raise Stopped(
            f"stopped by {e} at env step {env_steps}; the last checkpoint is at env "
            f"step {last_good}: python train.py resume={run_dir} continues the run"
        ) from None
    finally:
        if bar is not None:
            bar.close()
        if tb is not None:
            tb.close()
    return run_dir


def _clear_unsaved(run_dir: str) -> None:
    """Remove the metrics and tensorboard logs of a run that wrote no checkpoint."""
    import shutil

    log = os.path.join(run_dir, "metrics.jsonl")
    if os.path.exists(log):
        os.remove(log)
        print(
            f"note: {log}: removed the log of a run that saved nothing", file=sys.stderr
        )
    shutil.rmtree(os.path.join(run_dir, "tb"), ignore_errors=True)


def _fmt(x) -> str:
    return "-" if x is None else f"{x:.3g}"
