"""Walker solver settings: fidelity to dm_control's stepping and cost per env step.

    python -m bench.solver [--batch 256] [--steps 200] [--repeats 3]

For each `env.solver` (envs/walker.py SOLVERS): the one-control-step qvel error of MJX
against C MuJoCo run with dm_control's settings (Newton 100 / line search 50, tolerance
1e-8, eulerdamp on) from the states of a random-action reference trajectory, and MJX
control steps/s of `batch` envs with the episodic wrapper. Prints a table and writes
bench/results/solver-<platform>-<date>.json.
"""

from __future__ import annotations

import dataclasses
import os
import statistics
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# `python bench/<script>.py`: the repository first (bench/envs.py is not envs).
sys.path.insert(0, ROOT)

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from mujoco import mjx  # noqa: E402

from bench.common import parse_options, write_result  # noqa: E402
from envs import walker  # noqa: E402
from envs.episode import make_env  # noqa: E402
from mjx_dreamer.config.options import opt  # noqa: E402


def reference_states(steps: int, seed: int = 0):
    """(qpos, qvel, ctrl, qvel') of a random-action trajectory under dm_control's stepping."""
    m = walker.make_mj_model(solver="dm_control")
    m.opt.iterations, m.opt.ls_iterations, m.opt.tolerance = 100, 50, 1e-8
    d = mujoco.MjData(m)
    d.qpos[:] = [0.0, 0.0, 0.1, 0.3, -0.4, 0.1, -0.2, -0.3, 0.0]
    mujoco.mj_forward(m, d)
    rng = np.random.default_rng(seed)
    rows = {"qpos": [], "qvel": [], "ctrl": [], "next_qvel": []}
    for _ in range(steps):
        rows["qpos"].append(d.qpos.copy())
        rows["qvel"].append(d.qvel.copy())
        d.ctrl[:] = rng.uniform(-1.0, 1.0, 6)
        rows["ctrl"].append(d.ctrl.copy())
        mujoco.mj_step(m, d, nstep=walker.N_SUBSTEPS)
        rows["next_qvel"].append(d.qvel.copy())
    return {k: np.asarray(v, np.float32) for k, v in rows.items()}


def one_step_error(solver: str, ref: dict) -> np.ndarray:
    """[steps] max |qvel error| of one MJX control step from each reference state."""
    mj = walker.make_mj_model(solver=solver)
    model = mjx.put_model(mj, impl="jax")
    data0 = mjx.make_data(model, impl="jax")

    def step(qpos, qvel, ctrl):
        d = data0.replace(qpos=qpos, qvel=qvel, ctrl=ctrl)
        d = jax.lax.fori_loop(0, walker.N_SUBSTEPS, lambda _, x: mjx.step(model, x), d)
        return d.qvel

    args = (jnp.asarray(ref[k]) for k in ("qpos", "qvel", "ctrl"))
    out = np.asarray(jax.jit(jax.vmap(step))(*args))
    return np.abs(out - ref["next_qvel"]).max(axis=1)


def steps_per_s(solver: str, batch: int, steps: int, repeats: int) -> float:
    """MJX control steps/s of `batch` episodic envs at the default context."""
    env = make_env(walker.make_physics(solver))
    ctx = jnp.broadcast_to(jnp.asarray(walker.CONTEXTS.defaults), (batch, 1, 2))
    keys = jax.random.split(jax.random.key(0), batch)
    state = jax.jit(jax.vmap(env.reset))(keys, ctx)

    def run(s, key):
        def body(s, k):
            a = jax.random.uniform(k, (batch, 6), minval=-1.0, maxval=1.0)
            return jax.vmap(env.step)(s, a), None

        return jax.lax.scan(body, s, jax.random.split(key, steps))[0]

    f = jax.jit(run)
    state = jax.block_until_ready(f(state, jax.random.key(1)))  # compile + warm-up
    times = []
    for i in range(repeats):
        t0 = time.perf_counter()
        state = jax.block_until_ready(f(state, jax.random.key(2 + i)))
        times.append(time.perf_counter() - t0)
    return batch * steps / statistics.median(times)


@dataclasses.dataclass(frozen=True)
class Options:
    batch: int = opt(256, "envs of the timed MJX steps")
    steps: int = opt(200, "reference / timed steps")
    repeats: int = opt(3, "timed calls (median)")
    out: str = opt(os.path.join(os.path.dirname(__file__), "results"), "JSON folder")


def main() -> None:
    args = parse_options(Options, None, __doc__).options
    ref = reference_states(args.steps)
    rows = []
    for solver in walker.SOLVERS:
        err = one_step_error(solver, ref)
        rate = steps_per_s(solver, args.batch, args.steps, args.repeats)
        rows.append(
            {
                "solver": solver,
                "iterations": walker.SOLVERS[solver],
                "qvel_error_median": float(np.median(err)),
                "qvel_error_p90": float(np.percentile(err, 90)),
                "control_steps_per_s": rate,
            }
        )
    base = rows[0]["control_steps_per_s"]
    print(f"device: {jax.devices()[0].device_kind}  batch {args.batch}")
    print(
        f"{'solver':>11} {'qvel err median':>16} {'p90':>8} {'steps/s':>9} {'cost':>6}"
    )
    for r in rows:
        r["cost_vs_fast"] = base / r["control_steps_per_s"]
        print(
            f"{r['solver']:>11} {r['qvel_error_median']:>16.2e} "
            f"{r['qvel_error_p90']:>8.2e} {r['control_steps_per_s']:>9.0f} "
            f"{r['cost_vs_fast']:>6.2f}"
        )
    path = write_result(
        args.out, "solver", jax.devices()[0], {"rows": rows, **dataclasses.asdict(args)}
    )
    print("wrote", path)


if __name__ == "__main__":
    main()
