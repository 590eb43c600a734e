"""Train contextual DreamerV3 agents: ``python train.py env=walker mode=crssm [key=value ...]``.

The program is mjx_dreamer/cli/train.py (also installed as ``mjx-train``)."""

from mjx_dreamer.cli.train import main, script

__all__ = ["main"]

if __name__ == "__main__":
    script()
