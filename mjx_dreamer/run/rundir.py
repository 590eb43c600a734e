"""A run directory's config (no jax): read it, name a new one, resolve train.py's argv.

A run directory holds config.json, metrics.jsonl, tb/, the agent file and the
checkpoint (run/checkpoint.py), and after evaluation eval.jsonl / infer.jsonl.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time

from envs.contexts import VARIED
from mjx_dreamer import config as C
from mjx_dreamer.agent.context import READS_CONTEXT
from mjx_dreamer.run import files, lock
from mjx_dreamer.run.checkpoint import CHECKPOINT, read_meta

CONFIG = "config.json"
EVAL_FILE = "eval.jsonl"  # evaluation's rows (run/evaluation.py)
# The keys train.py resume=<dir> may change; everything else is the run's.
RESUME_KEYS = ("train.steps", "steps", "progress", "train.checkpoint_every", "evaluate")


def read_config(run_dir: str, need_checkpoint: bool = False) -> C.Config:
    """The Config of a run directory's config.json; CheckpointError (one line) when it
    is not a run directory, the file is damaged, or (need_checkpoint) it has none."""
    if not os.path.isdir(run_dir):
        raise files.CheckpointError(f"{run_dir} is not a directory")
    path = os.path.join(run_dir, CONFIG)
    if not os.path.isfile(path):
        raise files.CheckpointError(f"{run_dir} is not a run directory (no {CONFIG})")
    try:
        with open(path) as f:
            cfg = C.from_dict(json.load(f))
    except (json.JSONDecodeError, C.ConfigError, TypeError, AttributeError) as e:
        raise files.CheckpointError(f"corrupt {CONFIG} in {run_dir}: {e}") from None
    if need_checkpoint and not os.path.isfile(os.path.join(run_dir, CHECKPOINT)):
        raise files.CheckpointError(
            f"no checkpoint at {os.path.join(run_dir, CHECKPOINT)}"
        )
    return cfg


def default_run_dir(cfg: C.Config) -> str:
    """runs/<env>-<obs>-<mode>-<settings>-s<seeds>-<time>."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    settings = "+".join(cfg.setting)
    seeds = "+".join(str(s) for s in cfg.seeds)
    return os.path.join(
        "runs", f"{cfg.env.name}-{cfg.env.obs}-{cfg.mode}-{settings}-s{seeds}-{stamp}"
    )


def resolve(argv: list[str]) -> C.Config:
    """train.py's argv -> Config, every check that needs no jax done: resume=<dir>
    starts from that run's config.json and verified checkpoint, a new run's run_dir
    must be writable and hold no run."""
    given = [a.split("=", 1)[1] for a in argv if a.startswith("resume=")]
    if len(set(given)) > 1:
        raise C.ConfigError(f"resume is given twice ({given[0]!r} and {given[1]!r})")
    if given and not given[0]:
        raise C.ConfigError("resume= names no run directory (an unset variable?)")
    if not given:
        cfg = C.parse(argv)
        run_dir = cfg.run_dir or default_run_dir(cfg)
        if os.path.exists(os.path.join(run_dir, CHECKPOINT)):
            # A fresh run would append to its metrics and replace its checkpoint.
            raise C.ConfigError(
                f"run_dir={run_dir} already holds a run: pass resume={run_dir} to "
                "continue it, or choose another run_dir"
            )
        files.check_writable(run_dir, "run_dir")
        return dataclasses.replace(cfg, run_dir=run_dir)
    resume = given[0]
    lock.check_free(resume, "training run")  # in use says so before anything else
    try:
        base = read_config(resume, need_checkpoint=True)
    except files.CheckpointError as e:
        raise C.ConfigError(f"cannot resume: {e}") from None
    rest = [a for a in argv if not a.startswith("resume=")]
    for a in rest:
        if a.split("=", 1)[0] not in RESUME_KEYS:
            raise C.ConfigError(
                f"with resume= only {', '.join(RESUME_KEYS)} may change, not {a!r}"
            )
    cfg = C.parse(rest, base=base)
    path = os.path.join(resume, CHECKPOINT)
    files.verify_checked(path)  # a damaged checkpoint is refused before jax starts
    done = read_meta(path).get("env_steps", 0)
    if done > cfg.total_steps:
        raise C.ConfigError(
            f"steps={cfg.total_steps} is below the {done} env steps {resume} has "
            "trained: resume only continues a run"
        )
    files.check_writable(resume, "run directory")
    return dataclasses.replace(cfg, run_dir=resume, resume=resume)


def check_inferable(run_dir: str) -> None:
    """One-line ValueError (before anything is compiled) when a run's agents cannot
    infer the context: their networks read none, or they trained on one context."""
    cfg = read_config(run_dir)
    fixed = [s for s in cfg.setting if s not in VARIED]
    if cfg.mode not in READS_CONTEXT:
        raise ValueError(
            f"context=inferred: {run_dir} has mode={cfg.mode} agents, which read no "
            f"context (inference is for mode {' or '.join(READS_CONTEXT)})"
        )
    if fixed:
        raise ValueError(
            f"context=inferred: {run_dir} has setting={fixed[0]} agents, trained on one "
            "context (inference is for setting single_0, single_1 or dual)"
        )
