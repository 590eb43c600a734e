"""How long the paper's whole grid takes on one GPU: at a measured speed and at the FLOP floor.

    python -m bench.grid_time --measured bench/results/train-paper-gpu-2026-12-15.json

Counts one paper-config update's FLOPs (XLA cost analysis on the CPU backend, which
counts a scan body once: an undercount, docs/benchmarks.md) for CartPole / Walker x features / pixels,
multiplies by the grid's updates (the paper's grid: 10 configs x 10 seeds per task and
modality, 21 x 5 featurized experts per task; train ratio 512 on 16 x 64 windows, so
0.5 updates per env step) and divides by (a) the measured updates/s of the largest
agent batch in --measured, scaled by each cell's FLOPs against the measured cell's, and
(b) the card's dense bf16 and tf32 peaks. Writes bench/results/grid-time-<date>.json.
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

from bench.common import parse_options, write_result  # noqa: E402
from bench.train import PEAK_TFLOPS, cost_flops, one_agent_update  # noqa: E402
from mjx_dreamer import config as C  # noqa: E402
from mjx_dreamer.config.options import opt  # noqa: E402

MAIN_RUNS = 100  # (1 default + 3 settings x 3 modes) x 10 seeds, per task and modality
EXPERT_RUNS = 21 * 5  # featurized only


def paper_update_flops(env_name: str, obs: str) -> float:
    """XLA's FLOPs of one paper-config update of one agent (abstract shapes, CPU)."""
    cfg = C.parse([f"env={env_name}", f"env.obs={obs}", "mode=crssm"])
    return cost_flops(one_agent_update(cfg))


@dataclasses.dataclass(frozen=True)
class Options:
    measured: str = opt("", "a python -m bench.train GPU JSON (required)")
    out: str = opt(os.path.join(os.path.dirname(__file__), "results"), "JSON folder")


def main() -> None:
    args = parse_options(Options, None, __doc__, required=("measured",)).options
    with open(args.measured) as f:
        measured = json.load(f)
    best = max(measured["rows"], key=lambda r: r["updates_per_s_total"])
    card = measured.get("card", measured["device"])
    peak = next(v for k, v in PEAK_TFLOPS.items() if k in card)
    cells = []
    for env_name in ("cartpole", "walker"):
        for obs in ("features", "pixels"):
            flops = paper_update_flops(env_name, obs)
            runs = MAIN_RUNS + (EXPERT_RUNS if obs == "features" else 0)
            updates = runs * C.ENV_BUDGET[env_name] // 2
            cells.append(
                {"env": env_name, "obs": obs, "runs": runs, "updates": updates}
                | {"update_gflop": flops / 1e9}
            )
            print(f"{env_name} {obs}: {flops / 1e9:.1f} GFLOP per update", flush=True)
    ref = next(c for c in cells if c["env"] == "cartpole" and c["obs"] == "features")
    print(
        f"measured: {best['updates_per_s_total']:.1f} updates/s ({best['agents']} agents, "
        f"{card}, {os.path.basename(args.measured)}), paper CartPole features"
    )
    print(
        f"{'env':>8} {'obs':>8} {'runs':>5} {'updates':>10} {'GFLOP/upd':>9} "
        f"{'h measured':>10} {'h bf16 floor':>12} {'h tf32 floor':>12}"
    )
    for c in cells:
        rate = best["updates_per_s_total"] * ref["update_gflop"] / c["update_gflop"]
        flop = c["updates"] * c["update_gflop"] * 1e9
        c["hours_at_measured"] = c["updates"] / rate / 3600
        c["hours_bf16_floor"] = flop / (peak[0] * 1e12) / 3600
        c["hours_tf32_floor"] = flop / (peak[1] * 1e12) / 3600
    total = {k: sum(c[k] for c in cells) for k in ("runs", "updates")} | {
        k: sum(c[k] for c in cells)
        for k in ("hours_at_measured", "hours_bf16_floor", "hours_tf32_floor")
    }
    for c in [*cells, {"env": "all", "obs": "", "update_gflop": 0.0, **total}]:
        print(
            f"{c['env']:>8} {c['obs']:>8} {c['runs']:>5} {c['updates']:>10} "
            f"{c['update_gflop']:>9.1f} {c['hours_at_measured']:>10.1f} "
            f"{c['hours_bf16_floor']:>12.2f} {c['hours_tf32_floor']:>12.2f}"
        )
    note = (
        "hours_at_measured scale the measured paper-CartPole-features rate by FLOPs "
        "(assumes every cell runs at the same fraction of peak); floors are all update "
        "FLOPs at the dense peak; env stepping, evaluation and compiles not counted"
    )
    path = write_result(
        args.out,
        "grid-time",
        jax.devices()[0],
        {"measured": args.measured, "measured_row": best, "card": card}
        | {"peaks_tflops": peak, "cells": cells, "total": total, "note": note},
    )
    print("wrote", path)


if __name__ == "__main__":
    main()
