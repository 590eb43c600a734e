"""Test setup: CPU only, two XLA host devices as the CLI uses on 2 cores, unoptimised
XLA code generation and a persistent compilation cache (walker jits are 5-20 s)."""

import os
import subprocess
import sys

import pytest

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# The tests' programs are tiny and each compiles once: XLA's LLVM optimisation passes
# cost more than they save (about 40% of the suite's CPU time). Entry scripts run by
# the tests inherit the flag; the timed benchmarks in bench/ never set it.
if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (
        os.environ.get("XLA_FLAGS", "") + " --xla_backend_optimization_level=0"
    ).strip()
# As train.py does on a 2-core machine: 2-agent batches in the tests run sharded.
from mjx_dreamer.loop.sharding import use_host_devices  # noqa: E402

use_host_devices(2)

import jax  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CACHE = os.path.join(ROOT, ".jax_cache")
jax.config.update("jax_compilation_cache_dir", CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


def run_cli(script, *args, timeout=300, env=None):
    """Run an entry script (train.py, eval.py, dream.py) from the repo root as a user would."""
    cmd = [sys.executable, os.path.join(ROOT, script), *map(str, args)]
    return subprocess.run(
        cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout
    )


# One tiny trained run shared by the training, evaluation and inference tests: the
# debug preset's prefill (124 steps) and 3 chunks of 10 updates (40 steps), 2 agents
# (split over the 2 devices), sampled gravity and pole length. Tests that alter a run
# copy it first; the program compiles once per pytest process.
DEBUG_RUN = [
    "env=cartpole",
    "model=debug",
    "mode=crssm",
    "setting=dual",
    "train.chunk_iters=10",
    "train.checkpoint_every=1",
    "progress=false",
]
PREFILL, CHUNK = 124, 40


@pytest.fixture(scope="session")
def debug_run(tmp_path_factory):
    """Path of the shared run: DEBUG_RUN, seeds 0 and 42, PREFILL + 3 * CHUNK steps."""
    from mjx_dreamer.run import rundir, trainer

    d = tmp_path_factory.mktemp("debug") / "run"
    args = DEBUG_RUN + [f"steps={PREFILL + 3 * CHUNK}", "seeds=0,42", f"run_dir={d}"]
    return trainer.train(rundir.resolve(args))
