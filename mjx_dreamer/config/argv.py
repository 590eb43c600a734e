"""The ``key=value`` command line: presets first, then leaf overrides, then validation."""

from __future__ import annotations

import dataclasses

from mjx_dreamer.config.options import ConfigError, coerce, did_you_mean, short
from mjx_dreamer.config.presets import MODEL_TRAIN, PRESETS
from mjx_dreamer.config.schema import Config, all_keys, is_group, type_hints, validate

# Short top-level spellings for common nested keys.
ALIASES = {"obs": "env.obs", "steps": "train.steps", "seed": "seeds"}


def _unknown(key: str) -> ConfigError:
    extra = did_you_mean(key, all_keys() + list(ALIASES), cutoff=0.5)
    return ConfigError(f"unknown config key {key!r}{extra} (see --help)")


def _set_leaf(cfg, path: list[str], raw: str, full: str):
    hints = type_hints(type(cfg))
    if path[0] not in hints:
        raise _unknown(full)
    tp = hints[path[0]]
    if len(path) == 1:
        if is_group(tp):
            raise ConfigError(
                f"{full} selects a preset: {full}=<{'|'.join(PRESETS[full])}>"
            )
        return dataclasses.replace(cfg, **{path[0]: coerce(full, raw, tp)})
    if not is_group(tp):
        raise _unknown(full)
    sub = _set_leaf(getattr(cfg, path[0]), path[1:], raw, full)
    return dataclasses.replace(cfg, **{path[0]: sub})


def parse(argv: list[str], base: Config | None = None) -> Config:
    """Parse ``key=value`` arguments into a Config; presets apply before leaf overrides."""
    cfg = base or Config()
    pairs = []
    for arg in argv:
        if "=" not in arg:
            raise ConfigError(
                f"argument {short(arg)!r} is not of the form key=value (see --help)"
            )
        key, raw = arg.split("=", 1)
        key = ALIASES.get(key, key)
        first = next((r for k, r in pairs if k == key), None)
        if first is not None and first != raw:
            raise ConfigError(
                f"{key} is given twice ({short(first)!r} and {short(raw)!r})"
            )
        pairs.append((key, raw))
    presets = {k: v for k, v in pairs if k in PRESETS}
    if (
        "model" in presets
        and "train" not in presets
        and presets["model"] in MODEL_TRAIN
    ):
        presets["train"] = MODEL_TRAIN[presets["model"]]
    for group, name in presets.items():
        if name not in PRESETS[group]:
            raise ConfigError(
                f"{group}={short(name)!r} is not a preset; choose from "
                f"{list(PRESETS[group])}"
            )
        defaults = type(getattr(Config(), group))()
        overlay = dataclasses.replace(defaults, **PRESETS[group][name])
        cfg = dataclasses.replace(cfg, **{group: overlay})
    for key, raw in pairs:
        if key not in PRESETS:
            cfg = _set_leaf(cfg, key.split("."), raw, key)
    return validate(cfg)
