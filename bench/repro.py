"""Bit-reproducibility of batched env rollouts: the same keys and actions, twice.

    python -m bench.repro --env walker --episodes 50 --steps 1000

Each run is a fresh process that resets `episodes` envs at each of --contexts, steps
them with one fixed uniform random action sequence and sums their rewards; the runs
are plain and with XLA's deterministic-ops flag (`--xla_gpu_deterministic_ops=true`,
which only a GPU reads), twice each, alternated. A pair of runs is bit-identical when
every episode return matches to the bit. Prints a table and writes
bench/results/repro-<env>-<platform>-<date>.json. Not a test.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import tempfile
from types import SimpleNamespace

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from bench.common import parse_options, write_result  # noqa: E402
from mjx_dreamer.config.options import opt  # noqa: E402

FLAG = "--xla_gpu_deterministic_ops=true"


@dataclasses.dataclass(frozen=True)
class Options:
    env: str = opt("walker", "env name (walker, cartpole)")
    episodes: int = opt(50, "episodes per context")
    steps: int = opt(1000, "env steps per episode")
    contexts: str = opt("0.98,1.0;9.81,1.0;19.6,1.0", "contexts, ';'-separated")
    repeats: int = opt(2, "runs per mode (alternated)")
    child: str = opt("", "internal: write this run's returns to this JSON file")
    out: str = opt(os.path.join(ROOT, "bench", "results"), "JSON folder")


def rollout_returns(o: Options) -> dict:
    """Returns [K * episodes] of one fixed random-action rollout, and its seconds."""
    import time

    import jax
    import jax.numpy as jnp

    import envs

    env = envs.make(o.env)
    ctx = [[float(x) for x in c.split(",")] for c in o.contexts.split(";")]
    pools = jnp.repeat(jnp.asarray(ctx, jnp.float32), o.episodes, axis=0)[:, None]
    n = pools.shape[0]
    keys = jax.random.split(jax.random.key(0), n)
    acts = jax.random.uniform(
        jax.random.key(1), (o.steps, n, env.action_size), minval=-1.0, maxval=1.0
    )

    @jax.jit
    def run(keys, pools, acts):
        st = jax.vmap(env.reset)(keys, pools)

        def body(st, a):
            st = jax.vmap(env.step)(st, a)
            return st, st.reward

        return jax.lax.scan(body, st, acts)[1].sum(0)

    run(keys, pools, acts).block_until_ready()  # compile
    t0 = time.perf_counter()
    ret = run(keys, pools, acts).block_until_ready()
    return dict(
        returns=[float(x) for x in ret.tolist()],
        seconds=time.perf_counter() - t0,
        device=jax.devices()[0].device_kind,
        platform=jax.devices()[0].platform,
    )


def _spawn(argv: list[str], flag: bool) -> dict:
    """One fresh process's rollout_returns (with the deterministic-ops flag or not)."""
    env = dict(os.environ)
    if flag:
        env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " " + FLAG).strip()
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "r.json")
        cmd = [sys.executable, "-m", "bench.repro", *argv, f"--child={path}"]
        subprocess.run(cmd, cwd=ROOT, env=env, check=True)
        return json.load(open(path))


def compare(a: list[float], b: list[float]) -> dict:
    """Episodes that differ between two runs' returns, and the largest difference."""
    diff = [abs(x - y) for x, y in zip(a, b, strict=True)]
    return dict(
        identical=all(x == y for x, y in zip(a, b, strict=True)),
        episodes_differing=sum(d > 0 for d in diff),
        max_abs_diff=max(diff),
        mean_return=(sum(a) / len(a), sum(b) / len(b)),
    )


def main(argv: list[str] | None = None) -> None:
    got = parse_options(Options, argv, __doc__)
    o = got.options
    if o.child:
        with open(o.child, "w") as f:
            json.dump(rollout_returns(o), f)
        return
    argv = list(sys.argv[1:] if argv is None else argv)
    runs = {"plain": [], "deterministic": []}
    for _ in range(o.repeats):
        for mode in runs:
            runs[mode].append(_spawn(argv, mode == "deterministic"))
    rows = []
    print("| runs | identical | episodes differing | max abs diff | mean returns | s |")
    print("|---|---|---|---|---|---|")
    pairs = [(m, m, 0, 1) for m in runs] + [("plain", "deterministic", 0, 0)]
    for m1, m2, i, j in pairs:
        a, b = runs[m1][i], runs[m2][j]
        row = dict(runs=f"{m1} {i} vs {m2} {j}") | compare(a["returns"], b["returns"])
        row["seconds"] = (a["seconds"], b["seconds"])
        rows.append(row)
        mean = "/".join(f"{x:.2f}" for x in row["mean_return"])
        secs = "/".join(f"{x:.2f}" for x in row["seconds"])
        print(
            f"| {row['runs']} | {row['identical']} | {row['episodes_differing']} of "
            f"{len(a['returns'])} | {row['max_abs_diff']:.4g} | {mean} | {secs} |"
        )
    dev = runs["plain"][0]
    device = SimpleNamespace(device_kind=dev["device"], platform=dev["platform"])
    payload = dict(options=dataclasses.asdict(o), rows=rows)
    print(write_result(o.out, f"repro-{o.env}", device, payload))


if __name__ == "__main__":
    main()
