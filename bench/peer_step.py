"""Worker for bench/peer.py: the official DreamerV3 1.5.0 agent's train step, timed on request.

Runs in the peer's own virtual environment (bench/peer_setup.sh), never with this
repository's packages. Builds the agent for `defaults + dmc_proprio + small` on the CPU in
float32 with the observation / action spaces of dm_control walker-walk (24 vector inputs
in three keys, 6 actions; no image), batch 16 x 64, compiles one train step, then
answers lines on stdin:

    steps N      -> one line '@@ {"times": [...]}' with N warm train-step times in seconds
    profile DIR  -> one step under jax.profiler.trace(DIR), then '@@ {"trace": DIR}'
    quit

Everything the package prints goes to stderr; only '@@' lines are on stdout.
"""

from __future__ import annotations

import json
import os
import sys
import time

OUT = sys.stdout
sys.stdout = sys.stderr  # the package prints to stdout; keep it for the protocol

os.environ.setdefault("MUJOCO_GL", "egl")  # no rendering happens (render=False)


def say(obj: dict) -> None:
    OUT.write("@@ " + json.dumps(obj) + "\n")
    OUT.flush()


def build(batch: int, length: int, seed: int):
    """(agent, device batch) for the walker-walk proprio config at `small` size."""
    import dreamerv3
    import embodied
    import numpy as np
    from embodied.envs.dmc import DMC

    config = embodied.Config(dreamerv3.configs["defaults"])
    config = config.update(dreamerv3.configs["dmc_proprio"])
    config = config.update(dreamerv3.configs["small"])
    config = config.update(
        {
            "jax.platform": "cpu",
            "jax.precision": "float32",
            "jax.prealloc": False,
            "batch_size": batch,
            "batch_length": length,
            "run.train_ratio": 512,
            "envs.amount": 4,
            "task": "dmc_walker_walk",
            "seed": seed,
        }
    )
    env = dreamerv3.wrap_env(DMC("walker_walk", repeat=2, render=False), config)
    obs_space, act_space = env.obs_space, env.act_space
    step = embodied.Counter()
    agent = dreamerv3.Agent(obs_space, act_space, step, config)

    rng = np.random.default_rng(seed)
    data = {}
    for k, s in {**obs_space, **act_space}.items():
        shape = (batch, length) + tuple(s.shape)
        if s.dtype == bool or np.dtype(s.dtype) == np.bool_:
            data[k] = np.zeros(shape, bool)
        elif k == "action":
            data[k] = rng.uniform(-1, 1, shape).astype(s.dtype)
        elif k == "reward":
            data[k] = rng.uniform(0, 1, shape).astype(s.dtype)
        else:
            data[k] = rng.normal(size=shape).astype(s.dtype)
    data["is_first"][:, 0] = True
    sizes = {
        k: int(np.prod(s.shape))
        for k, s in obs_space.items()
        if not k.startswith("is_")
    }
    params = {k: int(v) for k, v in dreamerv3.jaxutils.Optimizer.PARAM_COUNTS.items()}
    env.close()
    return agent, agent._convert_inps(data, agent.train_devices), sizes, params


def main() -> None:
    batch, length = int(sys.argv[1]), int(sys.argv[2])
    import importlib.metadata as md

    import jax

    t0 = time.time()
    agent, data, sizes, params = build(batch, length, 0)
    state = None

    def step():
        nonlocal state
        t = time.perf_counter()
        _, state, _ = agent.train(data, state)
        jax.block_until_ready(agent.varibs)
        return time.perf_counter() - t

    step()  # compile
    step()
    versions = {
        p: md.version(p)
        for p in ("dreamerv3", "jax", "jaxlib", "optax", "tensorflow-probability")
    }
    say(
        {
            "ready": True,
            "compile_s": time.time() - t0,
            "obs": sizes,
            "params": params,
            "versions": versions,
            "xla_flags": os.environ.get("XLA_FLAGS", ""),
        }
    )
    for line in sys.stdin:
        cmd = line.split()
        if not cmd or cmd[0] == "quit":
            break
        if cmd[0] == "steps":
            say({"times": [step() for _ in range(int(cmd[1]))]})
        elif cmd[0] == "profile":
            with jax.profiler.trace(cmd[1]):
                step()
            say({"trace": cmd[1]})


if __name__ == "__main__":
    main()
