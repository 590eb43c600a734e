"""Dense-matmul throughput of this machine's JAX backend: the ceiling the update's FLOPs meet.

    python -m bench.peak [--sizes 64,256,1024,2048] [--batch 10]

Times f32 matmuls (and a batch of --batch independent 64-wide ones, the shape a vmapped
small agent produces) and reports GFLOP/s; writes bench/results/peak-<platform>-<date>.json.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# `python bench/<script>.py`: the repository first (bench/envs.py is not envs).
sys.path.insert(0, ROOT)

from bench.common import parse_options, write_result  # noqa: E402
from mjx_dreamer.config.options import opt  # noqa: E402


def _gflops(fn, args, flops: float, repeats: int = 5) -> float:
    import jax

    jax.block_until_ready(fn(*args))  # compile
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return flops / best / 1e9


@dataclasses.dataclass(frozen=True)
class Options:
    sizes: str = opt("64,256,1024,2048", "n of the n x n matmuls, comma-separated")
    batch: int = opt(10, "independent 64-wide matmuls, vmapped")
    rows: int = opt(4096, "rows of the 64-wide case")
    out: str = opt(os.path.join(ROOT, "bench", "results"), "folder of the JSON")


def main() -> None:
    args = parse_options(Options, None, __doc__).options
    import jax
    import jax.numpy as jnp

    key = jax.random.PRNGKey(0)
    rows = []
    for n in map(int, args.sizes.split(",")):
        a = jax.random.normal(key, (n, n), jnp.float32)
        g = _gflops(jax.jit(lambda x: x @ x), (a,), 2.0 * n**3, 3 if n > 1024 else 10)
        rows.append({"case": f"{n}x{n} @ {n}x{n}", "gflops": g})
    # What a vmapped agent batch looks like: B independent [rows, 64] @ [64, 64].
    x = jax.random.normal(key, (args.batch, args.rows, 64), jnp.float32)
    w = jax.random.normal(key, (args.batch, 64, 64), jnp.float32)
    f = jax.jit(jax.vmap(lambda x, w: jnp.tanh(x @ w) @ w))
    flops = 2 * 2.0 * args.batch * args.rows * 64 * 64
    g = _gflops(f, (x, w), flops, 10)
    rows.append(
        {"case": f"vmap {args.batch} x ([{args.rows},64] @ [64,64]) x2", "gflops": g}
    )
    print(f"{'case':>40} {'GFLOP/s':>9}")
    for r in rows:
        print(f"{r['case']:>40} {r['gflops']:>9.1f}")
    path = write_result(args.out, "peak", jax.devices()[0], {"rows": rows})
    print("wrote", path)


if __name__ == "__main__":
    main()
