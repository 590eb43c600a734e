"""Shared bits of the benchmark scripts: their options, provenance and the result file."""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import json
import os
import subprocess
import sys
import time
from typing import NoReturn

from mjx_dreamer.config import options

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def git_commit() -> str:
    """HEAD's sha; the GPU runner gets the tree without .git, so GIT_COMMIT wins."""
    if os.environ.get("GIT_COMMIT"):
        return os.environ["GIT_COMMIT"]
    done = subprocess.run(
        ["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True
    )
    return done.stdout.strip() or "unknown"


def cpu_seconds(pid: int | None = None) -> float:
    """Busy CPU seconds so far: of the whole machine (/proc/stat), or of one process."""
    tick = os.sysconf("SC_CLK_TCK")
    if pid is None:
        with open("/proc/stat") as f:
            fields = [int(x) for x in f.readline().split()[1:]]
        return (sum(fields) - fields[3] - fields[4]) / tick  # less idle and iowait
    with open(f"/proc/{pid}/stat") as f:
        rest = f.read().rsplit(")", 1)[1].split()
    return (int(rest[11]) + int(rest[12])) / tick  # utime + stime


def write_result(out_dir: str, name: str, device, payload: dict) -> str:
    """Write payload + command, commit, device and date as <out_dir>/<name>.json."""
    date = datetime.date.today().isoformat()
    record = {
        "command": "python " + " ".join(sys.argv),
        "commit": git_commit(),
        "device": device.device_kind,
        "platform": device.platform,
        "date": date,
        **payload,
    }
    os.makedirs(out_dir, exist_ok=True)
    path = os.path.join(out_dir, f"{name}-{device.platform}-{date}.json")
    # Through a temporary file: a run killed while writing leaves the last whole JSON.
    with open(path + ".tmp", "w") as f:
        json.dump(record, f, indent=1)
    os.replace(path + ".tmp", path)
    return path


def with_ratios(rows: list[dict], peak: tuple | None) -> list[dict]:
    """Rows with wall time relative to the first row, and TFLOP/s and fractions of the
    card's peaks where the first row counted one update's FLOPs (with the scans' trip
    counts where it has them, else XLA's cost analysis)."""
    one = rows[0]
    f = one.get("update_flops_trips") or one["update_flops"]
    for r in rows:
        r["wall_ratio_vs_1"] = r["chunk_seconds"] / one["chunk_seconds"]
        if f:
            r["tflops"] = f * r["updates_per_s_total"] / 1e12
            for name, value in zip(("bf16", "tf32", "fp32"), peak or (), strict=False):
                r[f"fraction_of_{name}_peak"] = r["tflops"] / value
    return rows


def wait_for_peers(barrier: str, timeout: float = 3600.0, poll: float = 0.2) -> None:
    """barrier 'PEERS:DIR': mark this process ready in DIR, then return once PEERS
    processes are (TimeoutError after timeout seconds)."""
    peers, _, folder = barrier.partition(":")
    os.makedirs(folder, exist_ok=True)
    open(os.path.join(folder, f"ready-{os.getpid()}"), "w").close()
    t_end = time.time() + timeout
    while sum(n.startswith("ready-") for n in os.listdir(folder)) < int(peers):
        if time.time() > t_end:
            raise TimeoutError(f"fewer than {peers} processes ready in {folder}")
        time.sleep(poll)


def defaults_then(defaults: list[str], overrides: list[str]) -> list[str]:
    """A script's default config keys, less those the command line sets, then the
    command line (the config refuses a key given twice)."""
    given = {o.split("=", 1)[0] for o in overrides}
    return [d for d in defaults if d.split("=", 1)[0] not in given] + list(overrides)


HELP_WORDS = ("-h", "--help")


def usage(cls, doc: str, rest: bool = False, words: str = "") -> str:
    """A bench script's --help: its docstring's first paragraph, then its options."""
    script = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else "<script>"
    line = f"usage: python bench/{script}"
    line += f" {words}" if words else ""
    line += " [key=value ...]"
    line += " [train.py config overrides: key=value ...]" if rest else ""
    return "\n".join(
        [
            doc.strip().split("\n\n")[0],
            "",
            line,
            "",
            "options (key=default, meaning; also --key value, --key=value, --flag, "
            "--no-flag):",
            *options.help_lines(cls),
        ]
    )


def refuse(message) -> NoReturn:
    """Bad input: one line `error: ...` on stderr, exit 2."""
    print(f"error: {' '.join(str(message).split())}", file=sys.stderr)
    sys.exit(2)


@contextlib.contextmanager
def refusing_bad_input():
    """Inside: a ConfigError (e.g. a bad config override given to C.parse) is refused
    as one line, exit 2."""
    try:
        yield
    except options.ConfigError as e:
        refuse(e)


def _unknown_option(cls, argv: list[str]) -> options.ConfigError | None:
    """With rest=True the framework passes an unknown --option on to the config
    overrides: the error for the first one (the values of --key value skipped)."""
    tps = options.hints(cls)
    args = iter(argv)
    for a in args:
        if not a.startswith("--") or len(a) == 2:
            continue
        body = a[2:]
        key = body.split("=", 1)[0].replace("-", "_")
        if key in tps:
            if "=" not in body and tps[key] is not bool:
                next(args, None)
        elif "=" in body or tps.get(key.removeprefix("no_")) is not bool:
            extra = options.did_you_mean(key, list(tps), cutoff=0.5)
            return options.ConfigError(
                f"unknown option {options.short(a)!r}{extra} (see --help)"
            )
    return None


def _take_repeated(
    argv: list[str], names: tuple[str, ...]
) -> tuple[list[str], dict[str, tuple[str, ...]]]:
    """(argv without them, {name: values}) for the options that may be given several
    times (--name v, --name=v, name=v), each value kept whole (commas included)."""
    values: dict[str, list[str]] = {n: [] for n in names}
    left: list[str] = []
    args = iter(argv)
    for a in args:
        dashed = a.startswith("--")
        key, eq, raw = (a[2:] if dashed else a).partition("=")
        key = key.replace("-", "_") if dashed else key
        if key not in values or not (eq or dashed):
            left.append(a)
            continue
        if not eq:
            raw = next(args, None)
            if raw is None:
                raise options.ConfigError(f"{a} needs a value")
        values[key].append(raw)
    return left, {n: tuple(v) for n, v in values.items() if v}


def parse_options(
    cls,
    argv: list[str] | None,
    doc: str,
    rest: bool = False,
    positional: bool = False,
    *,
    words: str = "",
    repeated: tuple[str, ...] = (),
    required: tuple[str, ...] = (),
) -> options.Parsed:
    """A bench script's command line (argv None: sys.argv[1:]) -> options.parse(cls,
    ...)'s Parsed(options, words, rest, given).

    -h / --help prints usage(...) and exits 0; bad input (an unknown key, a bad value)
    prints one line `error: ...` and exits 2. rest: key=value pairs that are not the
    options' pass through (train.py's config overrides); positional: words without
    '=' are kept (words names them in the usage line); repeated: tuple[str, ...]
    fields whose option may be given several times, one value each; required: fields
    that must be given.
    """
    argv = sys.argv[1:] if argv is None else list(argv)
    if any(a in HELP_WORDS for a in argv):
        try:
            print(usage(cls, doc, rest, words), flush=True)
        except BrokenPipeError:  # `--help | head`: the reader has all it wants
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        sys.exit(0)
    try:
        if rest and (e := _unknown_option(cls, argv)) is not None:
            raise e
        argv, many = _take_repeated(argv, repeated)
        got = options.parse(cls, argv, positional=positional, rest=rest)
        if many:
            opts = dataclasses.replace(got.options, **many)
            got = got._replace(options=opts, given=got.given | set(many))
        missing = [n for n in required if n not in got.given]
        if missing:
            raise options.ConfigError(
                f"give {' and '.join(f'{n}=...' for n in missing)} (see --help)"
            )
    except options.ConfigError as e:
        refuse(e)
    return got
