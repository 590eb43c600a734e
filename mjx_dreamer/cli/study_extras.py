"""The steps study.py runs on an evaluated program after its evaluation (docs/study.md):
the context inferred (infer.jsonl) and the dream panels (dreams/)."""

from __future__ import annotations

import json
import os
import shutil
import time

from mjx_dreamer import config as C


def run_extras(opts, p, d: str, rec: dict, pixels: bool) -> list[str]:
    """After evaluation, as study.py's options ask: the context inferred (opts.infer) and
    the dream panels (opts.dreams, pixel programs) of program p (a study.Program) whose
    agents read the context, in run dir d; each step is skipped when its file exists. A
    step that fails (e.g. out of device memory) is recorded in rec (<step>_error) and the
    next goes on. -> the steps that ran or failed."""
    from mjx_dreamer.agent.context import READS_CONTEXT
    from mjx_dreamer.run import inference

    if p.mode not in READS_CONTEXT:
        return []
    steps = []
    if opts.infer and not os.path.exists(os.path.join(d, inference.INFER_FILE)):
        steps.append(("infer", lambda: _infer(opts, p, d, rec)))
    if opts.dreams and pixels and not os.path.exists(os.path.join(d, DREAMS_JSON)):
        steps.append(("dreams", lambda: _dreams(p, d, rec)))
    for name, step in steps:
        rec.pop(f"{name}_error", None)
        try:
            step()
        except (RuntimeError, ValueError, MemoryError) as e:
            why = " ".join(str(e).split())[:300]
            rec[f"{name}_error"] = why
            print(f"[study] {p.name}: {name} failed: {why}", flush=True)
    return [name for name, _ in steps]


def _infer(opts, p, d: str, rec: dict) -> None:
    from mjx_dreamer.loop import infer
    from mjx_dreamer.run import inference

    t0 = time.time()
    episodes = opts.infer_episodes or opts.episodes
    spec = infer.InferSpec(points=opts.infer_points)
    info = inference.evaluate_inferred(d, episodes=episodes, spec=spec)
    rec["infer_seconds"] = time.time() - t0
    rec["infer"] = {k: info[k] for k in ("episodes", "candidates", "chunk")}
    print(f"[study] {p.name}: context inferred ({info['candidates']} candidates)")


def _dreams(p, d: str, rec: dict) -> None:
    from mjx_dreamer.analysis import dreams

    t0 = time.time()
    agent = dream_agent(C.from_dict(json.load(open(os.path.join(d, "config.json")))))
    summary = dreams.dream_run(d, agent=agent, out=os.path.join(d, DREAMS))
    rec["dreams"] = {"agent": agent, "seconds": time.time() - t0}
    rec["dreams"] |= {k: summary[k] for k in ("setting", "seed", "checkpoint_step")}
    print(f"[study] {p.name}: dreams of agent {agent} -> {summary['out']}")


DREAMS = (
    "dreams"  # a program's dream panels (dream.py's defaults: 0.1 m and 1.0 m poles)
)
DREAMS_JSON = os.path.join(DREAMS, "dreams.json")


def dream_agent(cfg: C.Config) -> int:
    """The agent whose dreams a pixel program shows: the first trained with the dreams'
    context dim (the last, CartPole's pole length) varied, else the first."""
    from mjx_dreamer.config.specs import agent_specs

    varied = ("single_1", "dual")  # the settings that vary the last of the two dims
    specs = agent_specs(cfg)
    return next((i for i, s in enumerate(specs) if s.setting in varied), 0)


def keep_dreams(src: str, dst: str) -> None:
    """Copy a program's dream panels (PNG strips and dreams.json, no GIFs) to dst."""
    d = os.path.join(src, DREAMS)
    if not os.path.isdir(d):
        return
    os.makedirs(os.path.join(dst, DREAMS), exist_ok=True)
    for name in sorted(os.listdir(d)):
        if name.endswith((".png", ".json")):
            shutil.copy(os.path.join(d, name), os.path.join(dst, DREAMS, name))
