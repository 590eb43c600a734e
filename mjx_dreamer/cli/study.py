"""One Table-1 block as one command: train each mode program, evaluate it, report.

A block is one (env, obs) row group of Table 1: the default-context agents, and the
hidden, concat and cRSSM agents of every training setting (docs/study.md). Each mode is
one vmapped program of settings x seeds agents; default and hidden share networks, so
they share a program. A program's ``eval.jsonl`` is written as soon as it finishes, so a
block cut short keeps what finished, and rerunning the command resumes it program by
program (a program with a checkpoint resumes training bit-exactly).
"""

from __future__ import annotations

import dataclasses
import json
import os
import time

from mjx_dreamer import config as C
from mjx_dreamer.cli import common, study_status
from mjx_dreamer.cli import study_extras as extras
from mjx_dreamer.cli import study_together as together
from mjx_dreamer.cli.study_blocks import BLOCKS, TARGETS, Program, programs
from mjx_dreamer.cli.study_keep import evaluated_dirs, keep, keep_log, report_block
from mjx_dreamer.config import options
from mjx_dreamer.config.options import NONNEG, POS, at_least, between, opt
from mjx_dreamer.loop.cores import usable_cores
from mjx_dreamer.run import files

# train.py keys that each program of a block sets itself, with what to use instead.
OWNED = {
    "env": "choose the block (block=walker-features, ...)",
    "obs": "choose the block (block=cartpole-pixels, ...)",
    "mode": "each program has its own (programs=crssm,... picks programs)",
    "setting": "each program has its own (settings=dual,... picks a slice)",
    "run_dir": "each program trains in <out>/<program> (set out=)",
    "resume": "rerunning the same study command resumes the block",
}


@dataclasses.dataclass(frozen=True)
class StudyOptions:
    """study.py's keys (the rest of the arguments are train.py overrides)."""

    block: str = opt(
        "cartpole-features", "the Table-1 block: (env, obs)", choices=tuple(BLOCKS)
    )
    out: str = opt("", "output folder (default runs/study-<block>)")
    seeds: int = opt(10, "seeds per cell", between(1, len(C.SEED_LABELS)))
    episodes: int = opt(50, "evaluation episodes per (agent, context)", POS)
    keep: str = opt("", "a folder that gets each finished program's small files")
    settings: str = opt("", "a slice of the block: only these training settings")
    programs: str = opt(
        "", "only these of its programs (hidden, crssm, concat, experts)"
    )
    infer: bool = opt(False, "then evaluate crssm / concat programs, context inferred")
    infer_episodes: int = opt(
        0,
        "episodes per (agent, context) with the context inferred (0: episodes=)",
        NONNEG,
    )
    infer_points: int = opt(11, "inference candidates per varied dim", at_least(2))
    dreams: bool = opt(False, "then the dream panels of crssm / concat pixel programs")
    seed_set: int = opt(
        0, "0: the paper's seed labels; k: disjoint ones", between(0, 99)
    )
    expert_part: tuple[int, ...] = opt(
        (),
        "i,n: the experts program trains part i of n of its contexts, as "
        "experts-part<i>of<n> (pieces that fit a GPU job's time limit)",
        POS,
    )
    seed_part: tuple[int, ...] = opt(
        (),
        "i,n: each program trains part i of n of its seeds, as <name>-seeds<i>of<n> "
        "(pieces that fit a GPU job's time limit; the report pools the parts)",
        POS,
    )
    baselines: bool = opt(
        True,
        "evaluate the random baselines with the first program evaluated in out; false "
        "for a later piece of a block whose first piece holds them (the report is then "
        "keep='s)",
    )
    status: bool = opt(
        False, "print each program's state and training time left, then exit"
    )
    together: int = opt(
        1,
        "k: train k programs at once, each in its own process on 1/k of the CPU "
        "cores (docs/study.md)",
        POS,
    )


def parse(argv: list[str]) -> tuple[StudyOptions, list[str]]:
    """Split argv into study options and train.py overrides (validated, no jax)."""
    for arg in argv:
        key = arg.partition("=")[0]
        if key in OWNED:
            raise C.ConfigError(f"{key}= is the block's to set: {OWNED[key]}")
    got = options.parse(StudyOptions, argv, rest=True)
    opts = got.options
    if not opts.out:
        opts = dataclasses.replace(
            opts, out=os.path.join("runs", "study-" + opts.block)
        )
    chosen = _selected(opts)
    if opts.expert_part and not any(p.setting == "experts" for p in chosen):
        raise C.ConfigError(
            "expert_part= splits the experts program, which this command does not run "
            "(block=walker-features programs=experts)"
        )
    if opts.seed_part:
        _check_seed_part(opts, chosen)
    for p in chosen:  # every program's config parses
        C.parse(program_args(opts, p, got.rest))
    cores = usable_cores()
    if opts.together > cores:
        raise C.ConfigError(
            f"together={opts.together} needs a core per program; this process may use "
            f"{cores}"
        )
    files.check_writable(opts.out, "out")
    if opts.keep:
        files.check_writable(opts.keep, "keep")
    return opts, got.rest


def _check_seed_part(opts: StudyOptions, chosen: tuple[Program, ...]) -> None:
    """seed_part=i,n: 1 <= i <= n <= every chosen program's seed count."""
    fewest = min(_seed_count(opts, p) for p in chosen)
    i, n = opts.seed_part if len(opts.seed_part) == 2 else (0, 0)
    if not 1 <= i <= n <= fewest:
        raise C.ConfigError(
            f"seed_part={','.join(map(str, opts.seed_part))} must be i,n with "
            f"1 <= i <= n <= {fewest} (the fewest seeds of a program it runs)"
        )


def _seed_count(opts: StudyOptions, p: Program) -> int:
    """Seeds of one program: seeds=, capped by the program's own count (experts' 5)."""
    return min(p.seeds, opts.seeds) if p.seeds else opts.seeds


def _selected(opts: StudyOptions) -> tuple[Program, ...]:
    """The programs a study command runs; a seed set k >= 1 names them <name>-set<k>,
    expert_part=i,n the experts program experts-part<i>of<n>, seed_part=i,n every
    program <name>-seeds<i>of<n>."""
    sel = programs(BLOCKS[opts.block], opts.settings, opts.programs)
    if len(opts.expert_part) == 2:
        part = "-part{}of{}".format(*opts.expert_part)
        sel = tuple(
            p._replace(name=p.name + part) if p.setting == "experts" else p for p in sel
        )
    if len(opts.seed_part) == 2:
        sel = tuple(
            p._replace(name=p.name + "-seeds{}of{}".format(*opts.seed_part))
            for p in sel
        )
    k = opts.seed_set
    return tuple(p._replace(name=f"{p.name}-set{k}") for p in sel) if k else sel


def program_args(opts: StudyOptions, p: Program, overrides: list[str]) -> list[str]:
    """train.py arguments of one program of the block."""
    b = BLOCKS[opts.block]
    # A program's own seed count (the experts' 5) caps seeds=, so that seeds= with
    # seed_set= can split the 100-agent experts program into pieces (docs/study.md).
    seeds = C.seed_labels(opts.seed_set, _seed_count(opts, p))
    if len(opts.seed_part) == 2:  # contiguous parts, the first ones one seed longer
        i, n = opts.seed_part
        q, r = divmod(len(seeds), n)
        start = (i - 1) * q + min(i - 1, r)
        seeds = seeds[start : start + q + (i <= r)]
    # model=study unless the overrides name another preset (the CPU protocol: model=cpu).
    preset = [] if any(a.startswith("model=") for a in overrides) else ["model=study"]
    args = [
        f"env={b.env}",
        f"obs={b.obs}",
        *preset,
        f"mode={p.mode}",
        f"setting={p.setting}",
        "seeds=" + ",".join(map(str, seeds)),
        *(
            ["expert_part=" + ",".join(map(str, opts.expert_part))]
            if opts.expert_part and p.setting == "experts"
            else []
        ),
        "progress=false",
        f"run_dir={os.path.join(opts.out, p.name)}",
    ]
    # The block's budget unless the overrides set one (a debug-sized check of the block);
    # keys through the config's aliases, so steps= and train.steps= both count.
    given = {C.ALIASES.get(k, k) for k in (a.split("=", 1)[0] for a in overrides)}
    if b.steps and "train.steps" not in given:
        args.append(f"steps={b.steps}")
    return args + overrides


def _train_argv(opts: StudyOptions, p: Program, overrides: list[str]) -> list[str]:
    """train.py arguments that start or resume one program (resume= once it has a
    checkpoint)."""
    from mjx_dreamer.run import checkpoint

    d = os.path.join(opts.out, p.name)
    if os.path.exists(os.path.join(d, checkpoint.CHECKPOINT)):
        return [f"resume={d}"]
    return program_args(opts, p, overrides)


def convergence(run_dir: str, target: float | None) -> list[dict]:
    """Per agent (specs.agent_specs order): first env step whose chunk return reached
    target (None: no target, e.g. Walker), the last and the best chunk return."""
    from mjx_dreamer.config.specs import agent_specs

    rows = [json.loads(x) for x in open(os.path.join(run_dir, "metrics.jsonl"))]
    rows = [r for r in rows if r.get("phase") == "train"]
    cfg = C.from_dict(json.load(open(os.path.join(run_dir, "config.json"))))
    out = []
    for i, spec in enumerate(agent_specs(cfg)):
        rets = [(r["env_steps"], r["per_agent"]["env/return"][i]) for r in rows]
        rets = [(s, v) for s, v in rets if v is not None]
        hit = None
        if target is not None:
            hit = next((s for s, v in rets if v >= target), None)
        rec = {"setting": spec.setting, "seed": spec.seed}
        if spec.context is not None:
            rec["context"] = list(spec.context)
        rec |= {
            "reached_at": hit,
            "last": rets[-1][1] if rets else None,
            "best": max((v for _, v in rets), default=None),
        }
        out.append(rec)
    return out


def run(opts: StudyOptions, overrides: list[str]) -> dict:
    """Train, evaluate (writing eval.jsonl per program) and report one block, holding
    the out folder's lock (run/lock.py)."""
    from mjx_dreamer.loop import sharding
    from mjx_dreamer.run import lock

    with lock.locked(opts.out, "study", enabled=sharding.is_main()):
        return _run_block(opts, overrides)


def _run_block(opts: StudyOptions, overrides: list[str]) -> dict:
    from mjx_dreamer.config import specs
    from mjx_dreamer.run import evaluation, rundir, trainer

    out, b = opts.out, BLOCKS[opts.block]
    os.makedirs(out, exist_ok=True)
    log_path = os.path.join(out, "study.json")
    log = json.load(open(log_path)) if os.path.exists(log_path) else {"programs": {}}
    log.update(block=opts.block, seeds=opts.seeds, overrides=overrides)
    log.setdefault("devices", []).append(_device())
    evaluated = lambda n: os.path.exists(os.path.join(out, n, evaluation.EVAL_FILE))
    # Random baselines once per block: the first program evaluated in it gets them.
    have_random = not opts.baselines or any(map(evaluated, os.listdir(out)))
    failed: list[str] = []  # extras that failed; the block goes on without them
    todo = [p for p in _selected(opts) if not evaluated(p.name)]
    k = opts.together
    trained: dict[str, float] = {}  # seconds of the programs together=k trained
    shared: dict[str, int] = {}  # how many programs each of them trained beside
    started: dict[str, list[str]] = {}  # the train.py arguments they started with
    for p in _selected(opts):
        d = os.path.join(out, p.name)
        rec = log["programs"].setdefault(p.name, {})
        if k > 1 and p in todo and p.name not in trained:  # the next k at once
            group = todo[todo.index(p) : todo.index(p) + k]
            jobs = [(q.name, _train_argv(opts, q, overrides)) for q in group]
            trained |= together.train_together(jobs)
            shared |= {q.name: len(group) for q in group}
            started |= dict(jobs)
        if evaluated(p.name):
            print(f"[study] {p.name}: evaluated already", flush=True)
            if "convergence" not in rec:  # evaluated, but stopped before this record
                rec.update(
                    agents=len(specs.agent_specs(rundir.read_config(d))),
                    convergence=convergence(d, TARGETS.get(b.env)),
                    times="not recorded: the study stopped before it wrote them",
                )
                _write_json(log_path, log)
        else:
            argv = started.get(p.name) or _train_argv(opts, p, overrides)
            t0 = time.time()
            if p.name in trained:  # its wall time ran beside the others'
                rec["together"] = shared[p.name]
            else:
                how = "resume" if argv[0].startswith("resume=") else "train"
                print(f"[study] {p.name}: {how} {' '.join(argv)}")
                trainer.train(rundir.resolve(argv))
            t1 = time.time()
            info = evaluation.evaluate_run(
                d, opts.episodes, random_baseline=not have_random
            )
            have_random = True
            seconds = trained.get(p.name, t1 - t0)
            rec.update(
                args=argv,
                train_seconds=rec.get("train_seconds", 0.0) + seconds,
                eval_seconds=time.time() - t1,
                agents=info["agents"],
                convergence=convergence(d, TARGETS.get(b.env)),
            )
            _write_json(log_path, log)
            print(
                f"[study] {p.name}: {seconds:.0f} s train, {time.time() - t1:.0f} s eval"
            )
        if ran := extras.run_extras(opts, p, d, rec, b.obs == "pixels"):
            _write_json(log_path, log)
        failed += [f"{p.name} {n}" for n in ran if f"{n}_error" in rec]
        if opts.keep:
            keep(d, os.path.join(opts.keep, p.name))
            extras.keep_dreams(d, os.path.join(opts.keep, p.name))
            keep_log(out, opts.keep)
    # The report covers every evaluated program in out (slices run earlier too).
    report_block(out, opts.keep, b.expert, opts.baselines, evaluated_dirs(out))
    _raise_failed(failed, log_path)
    return log


def _raise_failed(failed: list[str], log_path: str) -> None:
    """ValueError (exit 1) naming the extras that failed, once the block has finished."""
    if failed:
        raise ValueError(
            f"{', '.join(failed)} failed (why: study.json's *_error; rerunning the "
            f"command retries them): {log_path}"
        )


def _device() -> dict:
    """Where this (part of the) block ran: card, commit, start time."""
    import subprocess

    import jax

    # A copied tree without .git (a GPU host) passes its commit in GIT_COMMIT.
    git = ["git", "rev-parse", "HEAD"]
    commit = (
        os.environ.get("GIT_COMMIT")
        or subprocess.run(git, capture_output=True, text=True).stdout.strip()
    )
    return {
        "device": jax.devices()[0].device_kind,
        "count": jax.device_count(),
        "commit": commit or "unknown",
        "started": time.strftime("%Y-%m-%dT%H:%M:%S"),
    }


def _write_json(path: str, obj) -> None:
    from mjx_dreamer.run import files

    files.atomic_write(path, (json.dumps(obj, indent=1) + "\n").encode())


USAGE = """Run one Table-1 block (train, evaluate, report): ``python study.py block=cartpole-features``.

usage: python study.py [key=value ...] [train.py overrides, e.g. model.compute_dtype=bfloat16]

Trains every mode program of the block with the model=study preset (docs/study.md), writes
each program's eval.jsonl as soon as it finishes (keep= also copies its small files there,
gzipped), then <out>/report and <out>/report/claims.md over every program evaluated in
<out>. Rerun the same command to resume a block that was cut short. settings= runs a slice
of the block (e.g. settings=single_1: programs hidden-single_1, crssm-single_1,
concat-single_1); slices run one after another into one out= add up to the block;
programs= keeps only the named programs of the block (or of the slice). infer=true then
evaluates each crssm / concat program with the context inferred (infer.jsonl, as eval.py
context=inferred, over infer_episodes= episodes and infer_points= candidates per varied
dim; a pixel program's inference costs episodes x candidates decoded frames per step, so
fewer of either shorten it); dreams=true (pixel blocks) then writes the dream panels of each crssm /
concat program's first agent trained on varied pole lengths (<program>/dreams, as dream.py
with its defaults: 0.1 m and 1.0 m poles, each conditioned on both). A step of these that
fails (e.g. out of device memory) is recorded in study.json (<step>_error) and the block
goes on; the command then exits 1 naming it, and a rerun retries it. The block owns env=,
obs=, mode=, setting=, run_dir= and resume= (refused as overrides); steps= replaces a
block's own budget (the Walker block's 100k). together=k (a CPU) trains k programs at once, each
in its own process pinned to 1/k of the cores. status=true prints where each program of the
command stands (evaluated, chunk k of n with seconds per chunk and training time left, or not
started) and exits.
"""


def _run(parsed: tuple[StudyOptions, list[str]]) -> int:
    opts = parsed[0]
    if opts.status:  # reads the program folders only: nothing trains
        study_status.report(opts.out, [p.name for p in _selected(opts)], opts.together)
        return common.OK
    try:
        run(*parsed)
    except ValueError as e:  # a program's run or the report failed
        raise common.Failed(e) from None
    return common.OK


def main(argv: list[str] | None = None) -> int:
    """study.py's exit status."""
    return common.main(argv, parse, _run, lambda: common.usage(USAGE, StudyOptions))


def script() -> None:
    """The installed ``mjx-study`` command (and ``python study.py``): main with the caching malloc."""
    common.entry(main)
