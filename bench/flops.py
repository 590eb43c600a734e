"""One update's FLOPs with the scans' trip counts, and the fraction of a card's peak that
measured update times reach.

    python -m bench.flops --config "features:env=cartpole model=study" \\
        --measured "features:bench/results/train-study-gpu-h200-2026-12-21.json" \\
        --row "features:30:40.0:H200"

For each labelled --config (train.py arguments), compiles one agent's update for the CPU
from abstract shapes (bench/train.py one_agent_update) and counts the dots' and
convolutions' FLOPs of the optimized module, while bodies times their trip counts
(bench/xla_profile.py module_flops). G vmapped agents run the same products with an
agent axis, so they do G times one agent's count. Each --measured bench/train.py JSON
and each --row LABEL:AGENTS:MS:CARD (a time per update measured elsewhere, e.g. by a
study program's chunks) puts its time per update of all G agents beside G x the count:
TFLOP/s and the fraction of the card's dense bf16 peak (bench/train.py PEAK_TFLOPS).
Prints a table and writes bench/results/flops<suffix>-<platform>-<date>.json.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# `python bench/<script>.py`: the repository first (bench/envs.py is not envs).
sys.path.insert(0, ROOT)

import jax  # noqa: E402

from bench.common import parse_options, refuse, refusing_bad_input, write_result  # noqa: E402
from bench.train import PEAK_TFLOPS, one_agent_update  # noqa: E402
from bench.xla_profile import module_flops  # noqa: E402
from mjx_dreamer import config as C  # noqa: E402
from mjx_dreamer.config.options import opt  # noqa: E402


def agent_flops(overrides: list[str]) -> float:
    """Dot + convolution FLOPs of one agent's update under these train.py arguments."""
    with refusing_bad_input():
        cfg = C.parse(overrides)
    return module_flops(one_agent_update(cfg).as_text())


def measured_rows(spec: str) -> list[dict]:
    """LABEL:PATH of a bench/train.py JSON -> its rows as {label, agents, ms, card}."""
    label, _, path = spec.partition(":")
    with open(path) as f:
        rec = json.load(f)
    return [
        {
            "label": label,
            "agents": r["agents"],
            "ms": 1e3 / r["updates_per_s_per_agent"],  # one update of all G agents
            "card": rec["device"],
            "source": os.path.relpath(path, ROOT),
        }
        for r in rec["rows"]
    ]


def given_row(spec: str) -> dict:
    """LABEL:AGENTS:MS:CARD -> {label, agents, ms, card}."""
    parts = spec.split(":")
    if len(parts) != 4:
        refuse(f"--row {spec!r}: expected LABEL:AGENTS:MS:CARD")
    label, agents, ms, card = parts
    return {
        "label": label,
        "agents": int(agents),
        "ms": float(ms),
        "card": card,
        "source": "--row",
    }


def with_peak(row: dict, per_agent: float) -> dict:
    """row + FLOPs per update of its G agents, TFLOP/s and the bf16 dense peak's share."""
    flops = row["agents"] * per_agent
    tflops = flops / (row["ms"] / 1e3) / 1e12
    peak = next((v[0] for k, v in PEAK_TFLOPS.items() if k in row["card"]), None)
    return {
        **row,
        "gflop": flops / 1e9,
        "tflops": tflops,
        "of_bf16_peak": tflops / peak if peak else None,
    }


@dataclasses.dataclass(frozen=True)
class Options:
    config: tuple[str, ...] = opt(
        (), "'LABEL:key=value ...' (train.py arguments); repeat for more (required)"
    )
    measured: tuple[str, ...] = opt((), "'LABEL:PATH' of a bench/train.py JSON; repeat")
    row: tuple[str, ...] = opt((), "'LABEL:AGENTS:MS:CARD' measured elsewhere; repeat")
    out: str = opt(os.path.join(ROOT, "bench", "results"), "JSON folder")
    suffix: str = opt("", "appended to the JSON file name")


def main() -> None:
    args = parse_options(
        Options,
        None,
        __doc__,
        repeated=("config", "measured", "row"),
        required=("config",),
    ).options
    configs = dict(c.partition(":")[::2] for c in args.config)
    rows = [r for m in args.measured for r in measured_rows(m)]
    rows += [given_row(r) for r in args.row]
    unknown = sorted({r["label"] for r in rows} - set(configs))
    if unknown:
        refuse(f"rows labelled {unknown} have no --config of that label")
    per_agent = {k: agent_flops(v.split()) for k, v in configs.items()}
    for k, f in per_agent.items():
        print(f"{k}: {f / 1e9:.1f} GFLOP per agent update ({configs[k]})")
    rows = [with_peak(r, per_agent[r["label"]]) for r in rows]
    print(
        f"{'config':>10} {'agents':>6} {'card':>22} {'ms/upd':>8} {'GFLOP':>8} "
        f"{'TFLOP/s':>8} {'bf16 peak':>9}"
    )
    for r in rows:
        share = f"{r['of_bf16_peak']:.1%}" if r["of_bf16_peak"] is not None else "-"
        print(
            f"{r['label']:>10} {r['agents']:>6} {r['card'][:22]:>22} {r['ms']:8.1f} "
            f"{r['gflop']:8.0f} {r['tflops']:8.1f} {share:>9}"
        )
    path = write_result(
        args.out,
        f"flops{args.suffix}",
        jax.devices()[0],
        {
            "configs": configs,
            "gflop_per_agent_update": {k: f / 1e9 for k, f in per_agent.items()},
            "rows": rows,
        },
    )
    print("wrote", path)


if __name__ == "__main__":
    main()
