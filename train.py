"""Train contextual DreamerV3 agents: ``python train.py env=walker mode=crssm [key=value ...]``."""

from __future__ import annotations

import sys


def main(argv: list[str]) -> int:
    # Parse and check every input before jax is imported (seconds), so a typo is
    # reported at once and nothing is written for refused input.
    from mjx_dreamer import config as C
    from mjx_dreamer.cli import common
    from mjx_dreamer.run import files

    if any(a in ("-h", "--help", "help") for a in argv):
        print(common.help_text())
        return common.OK
    try:
        cfg = common.resolve(argv)
    except (C.ConfigError, files.CheckpointError, OSError) as e:
        common.error(e)
        return common.BAD_INPUT
    common.quiet_xla_log()
    from mjx_dreamer.run import sharding

    sharding.setup()  # before jax starts: a CPU device per core; multi-process job
    from mjx_dreamer.run import trainer

    files.enable_compile_cache()
    try:
        run_dir = trainer.train(cfg)
    except (files.CheckpointError, C.ConfigError, ValueError) as e:  # before the run
        common.error(e)
        return common.BAD_INPUT
    except trainer.NonFiniteError as e:
        common.error(e)
        return common.FAILED
    print(f"done: {run_dir}")
    if cfg.evaluate:
        from mjx_dreamer.run import evaluation

        try:
            info = evaluation.evaluate_run(run_dir)
        except (files.CheckpointError, ValueError) as e:
            common.error(e)
            return common.FAILED
        print(
            f"evaluated {info['agents']} agents x {info['contexts']} contexts "
            f"x {info['episodes']} episodes in {info['seconds']:.1f} s -> {run_dir}/eval.jsonl"
        )
    return common.OK


if __name__ == "__main__":
    from mjx_dreamer.run.hostmem import use_fast_malloc

    use_fast_malloc()  # re-exec once with a caching malloc for XLA's CPU buffers
    sys.exit(main(sys.argv[1:]))
