"""Evaluate runs on the 84-context grid (``python eval.py <run dir> ...``), or build the
report (``python eval.py report ...``); ``--help`` lists the keys.

The program is mjx_dreamer/cli/eval.py (also installed as ``mjx-eval``)."""

from mjx_dreamer.cli.eval import main, script

__all__ = ["main"]

if __name__ == "__main__":
    script()
