"""Train contextual DreamerV3 agents: ``python train.py env=walker mode=crssm [key=value ...]``."""

from __future__ import annotations

import sys


def main(argv: list[str]) -> int:
    # Parse and check every input before jax is imported (seconds), so a typo is
    # reported at once and nothing is written for refused input.
    from mjx_dreamer import cli, io
    from mjx_dreamer import config as C

    if any(a in ("-h", "--help", "help") for a in argv):
        print(cli.help_text())
        return cli.OK
    try:
        cfg = cli.resolve(argv)
    except (C.ConfigError, io.CheckpointError, OSError) as e:
        cli.error(e)
        return cli.BAD_INPUT
    cli.quiet_xla_log()
    from mjx_dreamer import sharding

    sharding.setup()  # before jax starts: a CPU device per core; multi-process job
    from mjx_dreamer import trainer

    io.enable_compile_cache()
    try:
        run_dir = trainer.train(cfg)
    except (io.CheckpointError, C.ConfigError, ValueError) as e:  # before the run
        cli.error(e)
        return cli.BAD_INPUT
    except trainer.NonFiniteError as e:
        cli.error(e)
        return cli.FAILED
    print(f"done: {run_dir}")
    if cfg.evaluate:
        from mjx_dreamer import eval_run

        try:
            info = eval_run.evaluate_run(run_dir)
        except (io.CheckpointError, ValueError) as e:
            cli.error(e)
            return cli.FAILED
        print(
            f"evaluated {info['agents']} agents x {info['contexts']} contexts "
            f"x {info['episodes']} episodes in {info['seconds']:.1f} s -> {run_dir}/eval.jsonl"
        )
    return cli.OK


if __name__ == "__main__":
    from mjx_dreamer.hostmem import use_fast_malloc

    use_fast_malloc()  # re-exec once with a caching malloc for XLA's CPU buffers
    sys.exit(main(sys.argv[1:]))
