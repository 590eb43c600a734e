"""Train contextual DreamerV3 agents: ``python train.py env=walker mode=crssm [key=value ...]``."""

from __future__ import annotations

import sys


def main(argv: list[str]) -> int:
    from mjx_dreamer import config as C

    if any(a in ("-h", "--help", "help") for a in argv):
        print(C.help_text())
        return 0
    try:
        from mjx_dreamer import sharding

        sharding.setup()  # before jax starts: a CPU device per core; multi-process job
        from mjx_dreamer import io, trainer

        cfg = trainer.resolve(argv)
    except (C.ConfigError, ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    io.enable_compile_cache()
    try:
        run_dir = trainer.train(cfg)
    except (trainer.NonFiniteError, io.CheckpointError, C.ConfigError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(f"done: {run_dir}")
    if cfg.evaluate:
        from mjx_dreamer import eval_run

        info = eval_run.evaluate_run(run_dir)
        print(
            f"evaluated {info['agents']} agents x {info['contexts']} contexts "
            f"x {info['episodes']} episodes in {info['seconds']:.1f} s -> {run_dir}/eval.jsonl"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
