"""Dreams of many worlds: ``python dream.py <run dir> [...] [key=value ...]``.

The program is mjx_dreamer/cli/dream.py (also installed as ``mjx-dream``)."""

from mjx_dreamer.cli.dream import main, script

__all__ = ["main"]

if __name__ == "__main__":
    script()
