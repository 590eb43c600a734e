"""Expose a ``Physics`` record with a context pool as a brax ``Env``.

Brax's wrappers own the episode logic: ``EpisodeWrapper`` adds the time limit and
``AutoResetWrapper`` restores the env's *first* state after ``done``. So under
``brax.envs.training.wrap`` each env keeps the context drawn at its ``reset`` (brax
re-draws only when the trainer calls ``reset`` again, e.g. ``num_resets_per_eval``);
our own ``envs.episode.make_env`` is the wrapper that changes context per episode.
brax is an optional extra: ``pip install -e '.[brax]'``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import Env, State

from envs.base import Physics

Array = jax.Array
OBS_MODES = ("features", "pixels")


def _device_put_replicated(x, devices):
    """Public-API stand-in for the removed jax.device_put_replicated: [D, ...] leaves."""
    mesh = jax.sharding.Mesh(np.array(devices), ("_replicated",))
    sharding = jax.sharding.NamedSharding(
        mesh, jax.sharding.PartitionSpec("_replicated")
    )
    return jax.tree.map(
        lambda v: jax.device_put(jnp.stack([jnp.asarray(v)] * len(devices)), sharding),
        x,
    )


def ensure_brax_jax_compat() -> None:
    """Let brax 0.14.2's trainers run on jax 0.10 (google/brax#671); idempotent."""
    # brax's ppo/sac/apg train and brax.training.pmap still call
    # jax.device_put_replicated, which jax 0.10 removed (AttributeError on access).
    try:
        jax.device_put_replicated  # noqa: B018
    except AttributeError:
        jax.device_put_replicated = _device_put_replicated


class BraxAdapter(Env):
    """brax Env over one Physics; each reset draws a context uniformly from a pool."""

    def __init__(self, physics: Physics, contexts: Array, obs: str = "features"):
        if obs not in OBS_MODES:
            raise ValueError(f"obs must be one of {OBS_MODES}, got {obs!r}")
        contexts = jnp.asarray(contexts, jnp.float32)
        if contexts.ndim != 2 or contexts.shape[1] != physics.contexts.dim:
            raise ValueError(
                f"contexts must be [P, {physics.contexts.dim}], got {contexts.shape}"
            )
        self._physics = physics
        self._contexts = contexts
        self._obs_mode = obs

    @property
    def physics(self) -> Physics:
        return self._physics

    @property
    def contexts(self) -> Array:
        """Context pool [P, C]."""
        return self._contexts

    def _observe(self, phys, context: Array):
        if self._obs_mode == "features":
            return self._physics.observe(phys)
        # brax's vision PPO looks for float images under "pixels/" keys.
        image = self._physics.render(phys, context)
        return {"pixels/view_0": image.astype(jnp.float32) / 255.0}

    def _to_physics_action(self, action: Array) -> Array:
        # brax PPO emits tanh-squashed reals in [-1, 1]. A binary discrete env gets one
        # real on the brax side (a > 0 -> action 1); a larger discrete env takes the
        # argmax of one real per action; continuous actions pass through.
        n = self._physics.action_size
        if not self._physics.discrete:
            return action
        index = (action[0] > 0).astype(jnp.int32) if n == 2 else jnp.argmax(action)
        return jax.nn.one_hot(index, n, dtype=jnp.float32)

    def reset(self, rng: Array) -> State:
        """rng key -> first State; info["context"] [C] is the episode's context."""
        k_ctx, k_phys = jax.random.split(rng)
        index = jax.random.randint(k_ctx, (), 0, self._contexts.shape[0])
        context = self._contexts[index]
        phys = self._physics.reset(k_phys, context)
        zero = jnp.zeros((), jnp.float32)
        return State(
            pipeline_state=phys,
            obs=self._observe(phys, context),
            reward=zero,
            done=zero,
            metrics={},
            info={"context": context},
        )

    def step(self, state: State, action: Array) -> State:
        """(State, action[action_size] in [-1, 1]) -> State; done = terminated (float)."""
        context = state.info["context"]
        phys, reward, terminated = self._physics.step(
            state.pipeline_state, self._to_physics_action(action), context
        )
        return state.replace(
            pipeline_state=phys,
            obs=self._observe(phys, context),
            reward=reward.astype(jnp.float32),
            done=terminated.astype(jnp.float32),
        )

    @property
    def observation_size(self):
        if self._obs_mode == "features":
            return self._physics.obs_size
        return {"pixels/view_0": (64, 64, 3)}

    @property
    def action_size(self) -> int:
        p = self._physics
        return 1 if p.discrete and p.action_size == 2 else p.action_size

    @property
    def backend(self) -> str:
        return "mjx"
