"""What train.py, eval.py and dream.py share: exit codes, --help, argument checks.

Imports no jax: every input is parsed and checked before jax starts (which takes
seconds), so a typo is reported at once and nothing is written for refused input.
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import os
import sys
import time

from mjx_dreamer import config as C
from mjx_dreamer.run import checkpoint, files

OK, FAILED, BAD_INPUT = 0, 1, 2
EXIT_TEXT = (
    "exit status: 0 done (and for --help); 2 bad input, refused before anything "
    "runs or is written (an unknown key, a value out of range, a missing or damaged "
    "run directory or checkpoint); 1 the run started and failed (e.g. a non-finite "
    "loss)."
)
LOG_TEXT = (
    "XLA's C++ log is hidden (TF_CPP_MIN_LOG_LEVEL=3 unless set); its 'Very slow "
    "compile? ... file a bug' line on a long first compile is not an error."
)


def quiet_xla_log() -> None:
    """Before jax starts: hide XLA's C++ log unless the user set its level.

    A first compile of a large program on a CPU makes XLA log "Very slow compile? If
    you want to file a bug ..." as an error; it is not one, and inside the progress bar
    it reads as a failure. Errors that matter still reach Python as exceptions.
    """
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")


def error(message: str) -> None:
    """One line on stderr."""
    print(f"error: {message}", file=sys.stderr)


def read_run_config(run_dir: str, need_checkpoint: bool = True) -> C.Config:
    """The Config of a run directory; CheckpointError if it is not one (or lacks a checkpoint)."""
    if not os.path.isdir(run_dir):
        raise files.CheckpointError(f"{run_dir} is not a directory")
    path = os.path.join(run_dir, "config.json")
    if not os.path.isfile(path):
        raise files.CheckpointError(
            f"{run_dir} is not a run directory (no config.json)"
        )
    try:
        with open(path) as f:
            cfg = C.from_dict(json.load(f))
    except (json.JSONDecodeError, TypeError, AttributeError) as e:
        raise files.CheckpointError(f"corrupt config.json in {run_dir}: {e}") from None
    if need_checkpoint and not os.path.isfile(
        os.path.join(run_dir, checkpoint.CHECKPOINT)
    ):
        raise files.CheckpointError(
            f"no checkpoint at {os.path.join(run_dir, checkpoint.CHECKPOINT)}"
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


RESUME_KEYS = ("train.steps", "steps", "progress", "train.checkpoint_every", "evaluate")


def resolve(argv: list[str]) -> C.Config:
    """train.py's argv -> Config; resume=<dir> starts from that run's config.json."""
    resume = next((a.split("=", 1)[1] for a in argv if a.startswith("resume=")), "")
    if not resume:
        cfg = C.parse(argv)
        run_dir = cfg.run_dir or default_run_dir(cfg)
        if os.path.exists(os.path.join(run_dir, checkpoint.CHECKPOINT)):
            # A fresh run would append to its metrics and replace its checkpoint.
            raise C.ConfigError(
                f"run_dir={run_dir} already holds a run: pass resume={run_dir} to "
                "continue it, or choose another run_dir"
            )
        return dataclasses.replace(cfg, run_dir=run_dir)
    try:
        base = read_run_config(resume)
    except files.CheckpointError as e:
        raise C.ConfigError(f"cannot resume: {e}") from None
    rest = [a for a in argv if not a.startswith("resume=")]
    for a in rest:
        if a.split("=", 1)[0] not in RESUME_KEYS:
            raise C.ConfigError(
                f"with resume= only {', '.join(RESUME_KEYS)} may change, not {a!r}"
            )
    cfg = C.parse(rest, base=base)
    return dataclasses.replace(cfg, run_dir=resume, resume=resume)


def parse_script_args(
    argv: list[str], keys: dict[str, type], script: str, prefix: str = ""
) -> tuple[list[str], dict]:
    """Split `<dir> ... key=value ...` into (dirs, typed options) for eval/dream scripts."""
    dirs, opts = [], {}
    for arg in argv:
        if "=" not in arg:
            dirs.append(arg)
            continue
        key, raw = arg.split("=", 1)
        key = key.removeprefix(prefix)
        if key not in keys:
            hint = difflib.get_close_matches(key, keys, n=1)
            extra = f"; did you mean {hint[0]!r}?" if hint else ""
            raise C.ConfigError(
                f"unknown key {key!r}{extra} (see python {script} --help)"
            )
        opts[key] = C.coerce(key, raw, keys[key])
    if not dirs:
        raise C.ConfigError(
            f"give at least one run directory (see python {script} --help)"
        )
    return dirs, opts


def help_text() -> str:
    """train.py --help: presets, choices, every key's default, meaning and range, exit codes."""
    from mjx_dreamer.config import help as config_help

    return "\n".join([config_help.help_text(), "", EXIT_TEXT, LOG_TEXT])
