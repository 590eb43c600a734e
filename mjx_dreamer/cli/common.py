"""What every entry script shares: one main (help, input checks before jax, XLA log,
devices, compile cache, exit codes) and the malloc re-exec of ``entry``.

Imports no jax: every input is parsed and checked before jax starts (which takes
seconds), so a typo is reported at once and nothing is written for refused input.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from typing import Any

from mjx_dreamer import config as C
from mjx_dreamer.config import options
from mjx_dreamer.run import files

OK, FAILED, BAD_INPUT = 0, 1, 2
STOPPED = 143  # 128 + SIGTERM: a training run stopped by SIGTERM or SIGINT
HELP_WORDS = ("-h", "--help", "help")
EXIT_TEXT = (
    "exit status: 0 done (and for --help); 2 bad input, refused before anything "
    "runs or is written (an unknown key, a value out of range, a missing or damaged "
    "run directory or checkpoint, an output folder that cannot be written, a run "
    "directory another process is using); 1 the run started and failed (e.g. a "
    "non-finite loss); 143 training stopped by SIGTERM or SIGINT (the message says "
    "where and how to resume)."
)
LOG_TEXT = (
    "XLA's C++ log is hidden (TF_CPP_MIN_LOG_LEVEL=3 unless set); its 'Very slow "
    "compile? ... file a bug' line on a long first compile is not an error."
)


class Refused(ValueError):
    """Input a run's own checks refuse before anything is written: exit 2."""


class Failed(RuntimeError):
    """A run that started and failed: exit 1."""


# What parse functions raise for bad input (one line, exit 2).
INPUT_ERRORS = (C.ConfigError, files.CheckpointError, Refused, OSError)


def error(message) -> None:
    """One line on stderr."""
    text = " ".join(str(message).split())
    print(f"error: {text}", file=sys.stderr)


def warn(message) -> None:
    """One warning line on stderr."""
    print(f"warning: {' '.join(str(message).split())}", file=sys.stderr)


def quiet_xla_log() -> None:
    """Before jax starts: hide XLA's C++ log unless the user set its level.

    A first compile of a large program on a CPU makes XLA log "Very slow compile? If
    you want to file a bug ..." as an error; it is not one, and inside the progress bar
    it reads as a failure. Errors that matter still reach Python as exceptions.
    """
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")


def say(text: str) -> None:
    """Print to stdout; a closed pipe (``| head``) ends the output quietly."""
    try:
        print(text, flush=True)
    except BrokenPipeError:
        # Nothing more can be written; keep Python from complaining at exit.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())


def main(
    argv: list[str] | None,
    parse: Callable[[list[str]], Any],
    run: Callable[[Any], int],
    help_text: Callable[[], str],
    jax: bool = True,
) -> int:
    """The one entry of every script: --help, parse(argv) before jax (bad input: one
    line, exit 2), then jax's setup (XLA log, a CPU device per core or the
    multi-process job, the compile cache) and run(parsed) -> exit code. run raises
    Refused (exit 2) or Failed (exit 1) with a one-line message; ConfigError and
    CheckpointError count as refused. jax=False: no jax setup (the report)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if any(a in HELP_WORDS for a in argv):
        say(help_text())
        return OK
    try:
        parsed = parse(argv)
    except INPUT_ERRORS as e:
        error(e)
        return BAD_INPUT
    if jax:
        quiet_xla_log()
        from mjx_dreamer.loop import sharding

        sharding.setup()  # before jax starts: a CPU device per core; multi-process job
        files.enable_compile_cache()
    try:
        return run(parsed)
    except (C.ConfigError, files.CheckpointError, Refused) as e:
        error(e)
        return BAD_INPUT
    except Failed as e:
        error(e)
        return FAILED


def entry(main_fn: Callable[[list[str]], int]) -> None:
    """``if __name__ == "__main__"`` of a script: re-exec once with the caching malloc
    (run/hostmem.py), then exit with main_fn(argv)'s status."""
    from mjx_dreamer.run.hostmem import use_fast_malloc

    use_fast_malloc()
    sys.exit(main_fn(sys.argv[1:]))


def usage(doc: str, options_cls=None, *more: str) -> str:
    """A script's --help: its docstring, its options with defaults, then the rest."""
    parts = [doc.strip()]
    if options_cls is not None:
        parts += ["", "keys (default, meaning):", *options.help_lines(options_cls)]
    return "\n".join([*parts, *more, "", EXIT_TEXT, LOG_TEXT])
