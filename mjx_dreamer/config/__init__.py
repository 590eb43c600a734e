"""The config tree of a training run, its presets and the ``key=value`` command line.

``from mjx_dreamer import config as C``: the schema's names (config/schema.py), the
command line (config/argv.py), config.json (config/serial.py), the option framework's
error and helpers (config/options.py) and the presets. Imports no jax.
"""

from mjx_dreamer.config.argv import ALIASES, parse
from mjx_dreamer.config.options import ConfigError, coerce, did_you_mean
from mjx_dreamer.config.presets import MODEL_TRAIN, PRESETS
from mjx_dreamer.config.schema import (
    CONTEXT_BOUNDS,
    ENV_BUDGET,
    RANDOM_SEEDS,
    SEED_LABELS,
    SEED_SET_STRIDE,
    SETTINGS,
    Config,
    EnvConfig,
    ModelConfig,
    TrainConfig,
    all_keys,
    iters_per_chunk,
    leaf_fields,
    num_chunks,
    seed_labels,
    seed_set_of,
    steps_written,
    validate,
)
from mjx_dreamer.config.serial import dumps, from_dict, to_dict

__all__ = [
    "ALIASES",
    "CONTEXT_BOUNDS",
    "ENV_BUDGET",
    "MODEL_TRAIN",
    "PRESETS",
    "RANDOM_SEEDS",
    "SEED_LABELS",
    "SEED_SET_STRIDE",
    "SETTINGS",
    "Config",
    "ConfigError",
    "EnvConfig",
    "ModelConfig",
    "TrainConfig",
    "all_keys",
    "coerce",
    "did_you_mean",
    "dumps",
    "from_dict",
    "iters_per_chunk",
    "leaf_fields",
    "num_chunks",
    "parse",
    "seed_labels",
    "seed_set_of",
    "steps_written",
    "to_dict",
    "validate",
]
