"""Run one Table-1 block (train, evaluate, report): ``python study.py block=cartpole-features``.

python study.py [block=cartpole-features|cartpole-pixels|walker-features] [out=runs/study-<block>]
                [seeds=10] [episodes=50] [keep=results/<folder>] [settings=a,b]
                [programs=hidden,crssm,concat] [infer=false] [dreams=false]
                [train.py overrides, e.g. model.compute_dtype=bfloat16]

Trains every mode program of the block with the model=study preset (docs/study.md), writes
each program's eval.jsonl as soon as it finishes (keep= also copies its small files there,
gzipped), then <out>/report and <out>/report/claims.md over every program evaluated in
<out>. Rerun the same command to resume a block that was cut short. settings= runs a slice
of the block (e.g. settings=single_1: programs hidden-single_1, crssm-single_1,
concat-single_1); slices run one after another into one out= add up to the block;
programs= keeps only the named programs of the block (or of the slice). infer=true then
evaluates each crssm / concat program with the context inferred (infer.jsonl, as eval.py
context=inferred); dreams=true (pixel blocks) then writes the dream panels of each crssm /
concat program's first agent trained on varied pole lengths (<program>/dreams, as dream.py
with its defaults: 0.1 m and 1.0 m poles, each conditioned on both). The block owns env=,
obs=, mode=, setting=, run_dir= and resume= (refused as overrides).
Exit status: 2 bad input, 1 a failed run.
"""

from __future__ import annotations

import sys


def main(argv: list[str]) -> int:
    if any(a in ("-h", "--help", "help") for a in argv):
        print(__doc__)
        return 0
    from mjx_dreamer import config as C
    from mjx_dreamer.cli import study

    try:
        opts, rest = study.parse(argv)
    except C.ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    from mjx_dreamer.run import files, sharding

    sharding.setup()  # before jax starts: a CPU device per core
    files.enable_compile_cache()
    try:
        study.run(opts, rest)
    except (files.CheckpointError, C.ConfigError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    from mjx_dreamer.run.hostmem import use_fast_malloc

    use_fast_malloc()  # re-exec once with a caching malloc for XLA's CPU buffers
    sys.exit(main(sys.argv[1:]))
