"""The training program: act -> replay -> learn, as jitted chunks vmapped over agents."""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from envs.base import Env, EnvState
from mjx_dreamer.agent.dreamer import Agent, AgentState, env_agent
from mjx_dreamer.config import Config
from mjx_dreamer.config.specs import agent_specs
from mjx_dreamer.loop import replay as rb
from mjx_dreamer.loop import rollout
from mjx_dreamer.loop.sharding import agent_mesh, over_agents

Array = jax.Array


class Runner(NamedTuple):
    """The one carry of the training scan (one agent; a leading axis batches agents)."""

    agent: AgentState
    act: rollout.ActCarry  # env states and policy carries, leaves [N, ...]
    replay: rb.Replay  # leaves [cap, N, ...]
    key: Array  # PRNG key of the loop
    env_steps: Array  # [] i32 env steps so far (counts N per iteration, prefill too)


class Program(NamedTuple):
    """What the host loop needs: the agent record and the jitted chunks."""

    agent: Agent
    mesh: Any  # jax Mesh over the agent axis, or None on one device
    init: Any  # (keys[G, 2], pools[G, P, C]) -> Runner with leading G
    prefill: Any  # Runner -> (Runner, metrics); random policy, no updates
    train_chunk: Any  # Runner -> (Runner, metrics); policy actions + updates

    @property
    def devices(self) -> int:
        """How many devices the agent axis is split over."""
        return 1 if self.mesh is None else self.mesh.size


TERM_SUM = "reward_term_sum/"  # + term name: the term's sum over the ended episodes


def _episode_stats(state: EnvState) -> dict[str, Array]:
    """Sums [] over the envs [N] whose episode ended at this row."""
    done = state.is_last
    terms = {
        TERM_SUM + k: jnp.where(done, v, 0.0).sum()
        for k, v in state.ep_reward_terms.items()
    }
    return {
        "episodes": done.sum(),
        "return_sum": jnp.where(done, state.ep_return, 0.0).sum(),
        "length_sum": jnp.where(done, state.t, 0).sum(),
        **terms,
    }


def make_program(cfg: Config, env: Env) -> Program:
    """Build the agent and the jitted, agent-vmapped init / prefill / train chunks."""
    agent = env_agent(cfg.model, cfg.mode, env)
    n = cfg.env.num_envs
    t = cfg.train
    capacity = max(-(-cfg.capacity // n), t.length + 1)
    policy = rollout.agent_policy(env, agent)
    policy_step = rollout.make_step(env, policy)
    random_step = rollout.make_step(env, rollout.random_policy(agent))

    def init(key: Array, pool: Array) -> Runner:
        k_agent, k_env, k_loop = jax.random.split(jax.random.fold_in(key, 2), 3)
        state = agent.init(k_agent)
        pools = jnp.broadcast_to(pool, (n, *pool.shape))  # every env walks one pool
        act = rollout.initial(env, policy, state, k_env, pools)
        # The ring's rows are shaped like a step's row (traced for shapes only).
        _, row = jax.eval_shape(policy_step, state, act, k_env)
        return Runner(
            agent=state,
            act=act,
            replay=rb.init(row, capacity),
            key=k_loop,
            env_steps=jnp.zeros((), jnp.int32),
        )

    def env_iteration(runner: Runner, random_policy: bool) -> tuple[Runner, dict]:
        key, k_act = jax.random.split(runner.key)
        step = random_step if random_policy else policy_step
        act, row = step(runner.agent, runner.act, k_act)
        runner = runner._replace(
            act=act,
            replay=rb.add(runner.replay, row),
            key=key,
            env_steps=runner.env_steps + n,
        )
        return runner, _episode_stats(act.env_state)

    def learn(runner: Runner) -> tuple[Runner, dict]:
        key, k_sample, k_update = jax.random.split(runner.key, 3)
        batch = rb.sample(runner.replay, k_sample, t.batch, t.length)
        state, metrics = agent.update(runner.agent, batch, k_update)
        return runner._replace(agent=state, key=key), metrics

    iters_per_block, updates_per_block = cfg.block

    def block(runner: Runner, _) -> tuple[Runner, dict]:
        # A static block of q env iterations and p updates keeps train_ratio exact
        # without a per-iteration lax.cond (docs/method.md 7.3).
        runner, ep = jax.lax.scan(
            lambda r, _: env_iteration(r, False), runner, None, iters_per_block
        )
        runner, metrics = jax.lax.scan(
            lambda r, _: learn(r), runner, None, updates_per_block
        )
        ep = jax.tree.map(lambda x: x.sum(0), ep)
        metrics = jax.tree.map(lambda x: x.mean(0), metrics)
        return runner, {**metrics, **ep}

    blocks_per_chunk = max(1, t.chunk_iters // iters_per_block)

    def prefill_body(runner: Runner) -> tuple[Runner, dict]:
        runner, ep = jax.lax.scan(
            lambda r, _: env_iteration(r, True), runner, None, cfg.prefill_iters
        )
        return runner, jax.tree.map(lambda x: x.sum(0), ep)

    def train_body(runner: Runner) -> tuple[Runner, dict]:
        return jax.lax.scan(block, runner, None, blocks_per_chunk)

    mesh = agent_mesh(len(agent_specs(cfg, env.contexts)), cfg.devices)
    return Program(
        agent=agent,
        mesh=mesh,
        init=over_agents(init, mesh),
        prefill=over_agents(prefill_body, mesh, donate=True),
        train_chunk=over_agents(train_body, mesh, donate=True),
    )
