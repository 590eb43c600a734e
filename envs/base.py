"""The env records shared by every environment (context spaces: envs/contexts.py).

A context is a plain float array ``[C]`` of physical values (C = 2 for both envs of
the paper). Environments are *records of pure functions* (``Physics`` for the raw
dynamics, ``Env`` for the episodic wrapper in ``envs/episode.py``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
from flax import struct

from envs.contexts import ContextSpace

Array = jax.Array


def no_reward_terms(physics: Any) -> dict[str, Array]:
    """An env whose reward is not a composition of named terms: {}."""
    del physics
    return {}


class Physics(NamedTuple):
    """Record of pure single-env functions for one contextual physical system.

    ``action`` is always a float vector [A]: one-hot for discrete action spaces,
    unclipped reals for continuous ones (``step`` clips).
    """

    name: str
    obs_size: int
    action_size: int
    discrete: bool
    episode_length: int  # time limit in control steps
    contexts: ContextSpace
    reset: Callable[[Array, Array], Any]  # (key, context[C]) -> physics state
    step: Callable[[Any, Array, Array], tuple[Any, Array, Array]]
    # (physics, action[A], context[C]) -> (physics', reward[], terminated[] bool)
    observe: Callable[[Any], Array]  # physics -> obs [O] f32
    render: Callable[[Any, Array], Array]  # (physics, context[C]) -> [64, 64, 3] uint8
    # physics -> {name: [] f32}: the terms of the reward `step` returns on reaching it
    reward_terms: Callable[[Any], dict[str, Array]] = no_reward_terms


@struct.dataclass
class EnvState:
    """One episodic env (vmap over N at call sites); see envs/episode.py."""

    physics: Any  # env-specific pytree (mjx.Data or analytic state)
    obs: Array  # [O] f32 observation at this row
    image: Array  # [64, 64, 3] uint8, or [0] uint8 for featurized runs
    reward: Array  # [] f32 reward received on arriving at obs (0 on is_first)
    is_first: Array  # [] bool
    is_last: Array  # [] bool (terminated or time limit)
    is_terminal: Array  # [] bool (time limit counts if time_limit_terminal)
    t: Array  # [] i32 steps since reset
    context: Array  # [C] f32 physical context of the current episode
    ctx_pool: Array  # [P, C] f32 contexts to draw episodes from
    ctx_order: Array  # [P] i32 shuffled order of the pool
    ctx_ptr: Array  # [] i32 position in ctx_order
    ep_return: Array  # [] f32 return of the episode so far (incl. this row)
    reward_terms: dict[str, Array]  # {name: [] f32} terms of `reward` (0 on is_first)
    ep_reward_terms: dict[
        str, Array
    ]  # {name: [] f32} their episode sums (as ep_return)
    key: Array  # PRNG key of this env


class Env(NamedTuple):
    """Record of pure episodic single-env functions (reset on the step after is_last)."""

    physics: Physics
    obs_size: int
    action_size: int
    discrete: bool
    pixels: bool
    episode_length: int
    contexts: ContextSpace
    reset: Callable[[Array, Array], EnvState]  # (key, ctx_pool[P, C]) -> state
    step: Callable[[EnvState, Array], EnvState]  # (state, action[A]) -> state


def local_device() -> jax.Device:
    """Where MJX models and data are built: this process's first device (under
    jax.distributed, jax.devices()[0] may belong to another process)."""
    return jax.local_devices()[0]
