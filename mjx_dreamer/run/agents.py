"""A run's agents: who they are (specs, keys, training contexts) and the agent file.

A run directory holds two states of its G agents, both written at every checkpoint:

- ``agent.msgpack`` (AGENT_FILE): the network parameters (``AgentParams``, leaves
  [G, ...]), all that evaluation and dreams read. Loading it builds only the agent.
- ``checkpoint.msgpack`` (checkpoint.CHECKPOINT): the whole training state (optimiser
  states, replay, env states, PRNG keys) that ``resume=`` continues from.

Run directories written before the agent file existed hold only the checkpoint;
``load_run`` then takes the parameters out of it (reading the whole file).
"""

from __future__ import annotations

import os
from typing import Any, NamedTuple

import jax
import numpy as np

import envs
from envs.base import Env
from mjx_dreamer import config as C
from mjx_dreamer.agent.dreamer import Agent, AgentParams, acting_params, env_agent
from mjx_dreamer.config.specs import AgentSpec, agent_specs
from mjx_dreamer.loop import sharding
from mjx_dreamer.run import checkpoint, files
from mjx_dreamer.run.rundir import read_config

Array = jax.Array
AGENT_FILE = checkpoint.AGENT_FILE


def agent_key(seed_label: int) -> Array:
    """PRNG key of an agent, derived from its seed label alone (batch-independent)."""
    return jax.random.PRNGKey(seed_label)


def training_pools(cfg: C.Config, env: Env) -> tuple[np.ndarray, np.ndarray]:
    """Keys [G, 2] and training contexts [G, P, C] of every agent of agent_specs."""
    space = env.contexts
    keys, pools = [], []
    for spec in agent_specs(cfg, space):
        k_ctx = jax.random.fold_in(agent_key(spec.seed), 1)
        pool = space.sample_train(
            k_ctx, spec.setting, cfg.env.num_contexts, spec.context
        )
        pools.append(np.asarray(space.validate(pool)))
        keys.append(np.asarray(agent_key(spec.seed)))
    return np.stack(keys), np.stack(pools)


def make_env(cfg: C.Config) -> Env:
    """The episodic env of a config."""
    return envs.from_config(cfg.env)


def build_agent(cfg: C.Config, env: Env) -> Agent:
    """The agent record of a config for this env's (static) sizes."""
    return env_agent(cfg.model, cfg.mode, env)


def save(run_dir: str, runner, meta: dict) -> None:
    """Write the checkpoint (whole runner) and the agent file of a batched runner.

    Every process must call it (the agent shards are gathered); process 0 writes.
    """
    host = sharding.to_host(runner)
    checkpoint.save_runner(run_dir, host, meta)
    checkpoint.save_checkpoint(
        run_dir, acting_params(host.agent), meta, name=AGENT_FILE
    )


class Run(NamedTuple):
    """A trained run as evaluation and dreams see it: the agent, not the trainer."""

    cfg: C.Config
    env: Env
    agent: Agent
    params: AgentParams  # leaves [G, ...] host arrays
    specs: list[AgentSpec]
    mesh: Any  # sharding.agent_mesh over the G agents, or None
    meta: dict  # {"chunk", "env_steps", ...} of the save the parameters come from


def load_run(run_dir: str) -> Run:
    """Read a run directory's agent file (or, for an older run, its checkpoint)."""
    cfg = read_config(run_dir)
    env = make_env(cfg)
    agent = build_agent(cfg, env)
    specs = agent_specs(cfg, env.contexts)
    if os.path.isfile(os.path.join(run_dir, AGENT_FILE)):
        keys = np.stack([np.asarray(agent_key(s.seed)) for s in specs])
        template = jax.eval_shape(
            jax.vmap(lambda k: acting_params(agent.init(k))), keys
        )
        params, meta = checkpoint.load_checkpoint(run_dir, template, name=AGENT_FILE)
    elif os.path.isfile(os.path.join(run_dir, checkpoint.CHECKPOINT)):
        params, meta = _params_from_checkpoint(run_dir, cfg, env)
    else:
        raise files.CheckpointError(
            f"no checkpoint in {run_dir}: neither {AGENT_FILE} nor {checkpoint.CHECKPOINT} "
            "(the run has not written its first checkpoint)"
        )
    mesh = sharding.agent_mesh(len(specs), cfg.devices)
    return Run(cfg, env, agent, params, specs, mesh, meta)


def _params_from_checkpoint(run_dir: str, cfg: C.Config, env: Env):
    """Older run dirs: the parameters out of the whole training checkpoint."""
    from mjx_dreamer.loop.train_loop import make_program  # its Runner shapes the file

    program = make_program(cfg, env)
    template = jax.eval_shape(program.init, *training_pools(cfg, env))
    runner, meta = checkpoint.load_runner(run_dir, template)
    return acting_params(runner.agent), meta
