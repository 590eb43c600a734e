"""python train.py env=walker mode=crssm [key=value ...]: train contextual DreamerV3
agents, one vmapped program of settings x seeds."""

from __future__ import annotations

from mjx_dreamer import config as C
from mjx_dreamer.cli import common
from mjx_dreamer.run import rundir


def help_text() -> str:
    """train.py --help: presets, choices, every key's default, meaning and range."""
    from mjx_dreamer.config import help as config_help

    return "\n".join([config_help.help_text(), "", common.EXIT_TEXT, common.LOG_TEXT])


def run(cfg: C.Config) -> int:
    """Train (and with evaluate=true evaluate) the run of a resolved config."""
    from mjx_dreamer.run import evaluation, files, trainer

    try:
        run_dir = trainer.train(cfg)
    except ValueError as e:  # refused by the run's own checks before it started
        raise common.Refused(e) from None
    except trainer.NonFiniteError as e:
        raise common.Failed(e) from None
    except trainer.Stopped as e:  # SIGTERM / SIGINT: where it stopped, how to resume
        common.error(e)
        return common.STOPPED
    common.say(f"done: {run_dir}")
    if cfg.evaluate:
        try:
            info = evaluation.evaluate_run(run_dir)
        except (files.CheckpointError, ValueError) as e:
            raise common.Failed(e) from None
        common.say(
            f"evaluated {info['agents']} agents x {info['contexts']} contexts "
            f"x {info['episodes']} episodes in {info['seconds']:.1f} s -> "
            f"{run_dir}/eval.jsonl"
        )
    return common.OK


def main(argv: list[str] | None = None) -> int:
    """train.py's exit status."""
    return common.main(argv, rundir.resolve, run, help_text)


def script() -> None:
    """The installed ``mjx-train`` command (and ``python train.py``): main with the caching malloc."""
    common.entry(main)
