"""One Table-1 block (train, evaluate, report): ``python study.py block=cartpole-features``.

The program is mjx_dreamer/cli/study.py (also installed as ``mjx-study``)."""

from mjx_dreamer.cli.study import main, script

__all__ = ["main"]

if __name__ == "__main__":
    script()
