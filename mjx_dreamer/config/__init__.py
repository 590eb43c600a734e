"""The config tree, its presets and the ``key=value`` command line (imports no jax)."""

from mjx_dreamer.config.schema import *  # noqa: F403
