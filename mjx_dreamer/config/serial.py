"""A Config to and from its JSON form (a run's config.json), every value type-checked."""

from __future__ import annotations

import dataclasses
import json
import typing
from typing import Literal

from mjx_dreamer.config.options import ConfigError, short
from mjx_dreamer.config.schema import Config, is_group, type_hints, validate


def to_dict(cfg: Config) -> dict:
    return dataclasses.asdict(cfg)


# The keys every config.json has (a file without them is not a run's config).
REQUIRED = ("env", "model", "train", "mode", "setting", "seeds")


def _typed(key: str, v, tp):
    """A config.json value checked against its annotation (ConfigError if it is not)."""
    origin = typing.get_origin(tp)
    if origin is Literal:
        if v not in typing.get_args(tp):
            raise ConfigError(
                f"{key}={short(repr(v))} is not one of {list(typing.get_args(tp))}"
            )
        return v
    if origin is tuple:
        (elem, *_) = typing.get_args(tp)
        if not isinstance(v, (list, tuple)):
            raise ConfigError(f"{key}={v!r} is not a list")
        return tuple(_typed(key, x, elem) for x in v)
    if tp is bool:
        ok = isinstance(v, bool)
    elif tp is int:
        ok = isinstance(v, int) and not isinstance(v, bool)
    elif tp is float:
        ok = isinstance(v, (int, float)) and not isinstance(v, bool)
        v = float(v) if ok else v
    elif tp is str:
        ok = isinstance(v, str)
    else:
        ok = True
    if not ok:
        name = getattr(tp, "__name__", str(tp))
        raise ConfigError(f"{key}={short(repr(v))} is not a valid {name}")
    return v


def from_dict(d: dict) -> Config:
    """Rebuild a validated Config from ``to_dict`` output (a run's config.json):
    ConfigError (one line) for a missing group, an unknown key or a wrongly typed value.
    Keys a file lacks take their defaults."""
    if not isinstance(d, dict):
        raise ConfigError(f"the config is a {type(d).__name__}, not a mapping")
    missing = [k for k in REQUIRED if k not in d]
    if missing:
        raise ConfigError(f"the config has no {missing[0]!r} (not a run's config)")

    def build(cls, data, prefix):
        if not isinstance(data, dict):
            raise ConfigError(f"{prefix.rstrip('.')} is not a mapping")
        hints = type_hints(cls)
        unknown = [k for k in data if k not in hints]
        if unknown:
            raise ConfigError(f"unknown config key {prefix + unknown[0]!r}")
        kwargs = {}
        for name, tp in hints.items():
            if name not in data:
                continue
            v = data[name]
            key = prefix + name
            kwargs[name] = (
                build(tp, v, key + ".") if is_group(tp) else _typed(key, v, tp)
            )
        return cls(**kwargs)

    return validate(build(Config, d, ""))


def dumps(cfg: Config) -> str:
    return json.dumps(to_dict(cfg), indent=2, sort_keys=True)
