"""One option framework for every script: frozen dataclasses whose fields carry their
help text and allowed range, one ``key=value`` parser and a generated ``--help``.

A script declares its options as a frozen dataclass with ``opt(...)`` fields::

    @dataclasses.dataclass(frozen=True)
    class Options:
        episodes: int = opt(50, "episodes per (agent, context)", check=POS)

``parse(Options, argv)`` reads ``key=value`` (also spelled ``--key=value``, ``--key
value``, and ``--flag`` / ``--no-flag`` for booleans, dashes read as underscores)
into an instance, checks every value's type, choices and range, and
suggests the closest key for an unknown one. Types: str, int, float, bool, Literal
(the choices; or ``choices=`` metadata for a str), tuples of those (comma-separated)
and ``X | None`` (``none`` reads as None). Imports no jax.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import types
import typing
from collections.abc import Callable
from typing import Any, Literal, NamedTuple


class ConfigError(ValueError):
    """A bad command-line key or value (printed as one line by the entry scripts)."""


class Check(NamedTuple):
    """An allowed range: ok(value) and how to say it ('> 0')."""

    ok: Callable[[Any], bool]
    need: str


POS = Check(lambda v: v > 0, "> 0")
NONNEG = Check(lambda v: v >= 0, ">= 0")
UNIT = Check(lambda v: 0 <= v <= 1, "in [0, 1]")
UNIT_OPEN = Check(lambda v: 0 <= v < 1, "in [0, 1)")
# No value of the CLI is longer: a longer one is a mistake, and echoing it is noise.
MAX_VALUE = 1000


def at_least(lo, text: str = "") -> Check:
    """Check value >= lo (text: how to say it, default '>= lo')."""
    return Check(lambda v: v >= lo, text or f">= {lo}")


def between(lo, hi, text: str = "") -> Check:
    """Check lo <= value <= hi."""
    return Check(lambda v: lo <= v <= hi, text or f"in [{lo}, {hi}]")


def opt(default, help: str, check: Check | None = None, **meta):
    """A dataclass field with its help text and allowed range (check) as metadata."""
    md = {"help": help, "check": check, **meta}
    if isinstance(default, (list, dict, set)):
        raise TypeError("mutable defaults: use a tuple")
    return dataclasses.field(default=default, metadata=md)


def did_you_mean(word: str, choices, cutoff: float = 0.6) -> str:
    """'; did you mean 'x'?' for the closest of choices, or '' when none is close."""
    hint = difflib.get_close_matches(word, list(choices), n=1, cutoff=cutoff)
    return f"; did you mean {hint[0]!r}?" if hint else ""


def short(raw: str, n: int = 60) -> str:
    """A value as an error message quotes it: at most n characters."""
    return raw if len(raw) <= n else raw[: n - 3] + "..."


def choices_of(tp) -> tuple | None:
    """The choices of a Literal annotation, else None."""
    return typing.get_args(tp) if typing.get_origin(tp) is Literal else None


def coerce(key: str, raw: str, tp):
    """Convert a CLI string to the annotated type (ints with _, bools, tuples, Literals)."""
    if len(raw) > MAX_VALUE:
        raise ConfigError(f"{key}: a value of {len(raw)} characters is too long")
    origin = typing.get_origin(tp)
    if origin in (types.UnionType, typing.Union):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if raw.lower() == "none" and len(args) < len(typing.get_args(tp)):
            return None
        return coerce(key, raw, args[0]) if len(args) == 1 else raw
    if origin is Literal:
        choices = typing.get_args(tp)
        if raw not in choices:
            extra = did_you_mean(raw, choices)
            raise ConfigError(
                f"{key}={short(raw)!r} is not one of {list(choices)}{extra}"
            )
        return raw
    if origin is tuple:
        (elem, *_rest) = typing.get_args(tp)
        parts = [p for p in raw.split(",") if p.strip()]
        return tuple(coerce(key, p.strip(), elem) for p in parts)
    if tp is bool:
        if raw.lower() in ("1", "true", "yes", "on"):
            return True
        if raw.lower() in ("0", "false", "no", "off"):
            return False
        raise ConfigError(f"{key}={short(raw)!r} is not a bool (true/false)")
    try:
        if tp is int:
            return int(raw.replace("_", ""))
        if tp is float:
            v = float(raw.replace("_", ""))
            if not math.isfinite(v):
                raise ValueError
            return v
    except ValueError:
        raise ConfigError(
            f"{key}={short(raw)!r} is not a valid {tp.__name__}"
        ) from None
    if tp is str:
        return raw
    raise ConfigError(f"cannot parse {key}={short(raw)!r}")


def check(key: str, value, field: dataclasses.Field) -> None:
    """Raise ConfigError when a value is outside its field's range or choices."""
    choices = field.metadata.get("choices")
    if choices is not None and value not in choices:
        extra = did_you_mean(str(value), choices)
        raise ConfigError(
            f"{key}={short(str(value))!r} is not one of {list(choices)}{extra}"
        )
    rng = field.metadata.get("check")
    if rng is None or value is None:
        return
    values = value if isinstance(value, tuple) else (value,)
    for v in values:
        if (isinstance(v, float) and not math.isfinite(v)) or not rng.ok(v):
            raise ConfigError(f"{key} must be {rng.need}, got {v!r}")


def hints(cls) -> dict[str, Any]:
    """The resolved annotations of a dataclass."""
    return typing.get_type_hints(cls)


class Parsed(NamedTuple):
    """What parse read."""

    options: Any  # the options dataclass instance
    words: list[str]  # positional words, in order
    rest: list[str]  # the arguments that are not the dataclass's (rest=True)
    given: frozenset[str]  # the fields the arguments set


def parse(
    cls,
    argv: list[str],
    *,
    positional: bool = False,
    rest: bool = False,
    aliases: dict[str, str] | None = None,
    prefix: str = "",
) -> Parsed:
    """argv -> Parsed(options, positional words, other arguments, keys given).

    positional: words without '=' are collected (else refused); rest: key=value pairs
    whose key is not a field are passed through (else refused with a suggestion);
    prefix: keys may also be spelled <prefix><key> (e.g. eval.episodes).
    """
    fields = {f.name: f for f in dataclasses.fields(cls)}
    tps = hints(cls)
    aliases = dict(aliases or {})
    if prefix:
        aliases |= {prefix + k: k for k in fields}
    values: dict[str, Any] = {}
    words: list[str] = []
    others: list[str] = []

    def put(key: str, raw: str) -> None:
        name = aliases.get(key, key)
        if name not in fields:
            if rest:
                others.append(f"{key}={raw}")
                return
            extra = did_you_mean(key, list(fields) + list(aliases), cutoff=0.5)
            raise ConfigError(f"unknown key {short(key)!r}{extra} (see --help)")
        v = coerce(name, raw, tps[name])
        if name in values and values[name] != v:
            raise ConfigError(
                f"{name} is given twice ({values[name]!r} and {short(raw)!r})"
            )
        check(name, v, fields[name])
        values[name] = v

    args = list(argv)
    while args:
        a = args.pop(0)
        if a.startswith("--") and len(a) > 2:
            body = a[2:]
            if "=" in body:
                k, raw = body.split("=", 1)
                put(k.replace("-", "_"), raw)
                continue
            k = body.replace("-", "_")
            k = aliases.get(k, k)
            if k in fields and tps[k] is bool:
                put(k, "true")
            elif k.startswith("no_") and tps.get(k[3:]) is bool:
                put(k[3:], "false")
            elif k in fields:
                if not args:
                    raise ConfigError(f"--{body} needs a value")
                put(k, args.pop(0))
            elif rest:
                others.append(a)
            else:
                extra = did_you_mean(k, list(fields), cutoff=0.5)
                raise ConfigError(f"unknown option {short(a)!r}{extra} (see --help)")
        elif "=" in a and not a.startswith("="):
            put(*a.split("=", 1))
        elif positional:
            words.append(a)
        else:
            raise ConfigError(
                f"argument {short(a)!r} is not of the form key=value (see --help)"
            )
    return Parsed(cls(**values), words, others, frozenset(values))


def help_lines(cls, width: int = 24) -> list[str]:
    """'  key=default   help [choices] [range]' for every field of an options dataclass."""
    lines = []
    tps = hints(cls)
    for f in dataclasses.fields(cls):
        text = f.metadata.get("help", "")
        ch = choices_of(tps[f.name]) or f.metadata.get("choices")
        if ch:
            text += f" [{'|'.join(map(str, ch))}]"
        rng = f.metadata.get("check")
        if rng is not None and rng.need not in text:
            text += f" [{rng.need}]"
        lines.append(f"  {f'{f.name}={shown(f.default)}':{width}s} {text}")
    return lines


def shown(value) -> str:
    """A value as it is written on the command line (1,2; true; none)."""
    if isinstance(value, tuple):
        return ",".join(map(str, value))
    if isinstance(value, bool) or value is None:
        return str(value).lower()
    return str(value)
