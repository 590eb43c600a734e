"""Context spaces and the env records shared by every environment.

A context is a plain float array ``[C]`` of physical values (C = 2 for both envs of
the paper). Environments are *records of pure functions* (``Physics`` for the raw
dynamics, ``Env`` for the episodic wrapper in ``envs/episode.py``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

Array = jax.Array


@dataclasses.dataclass(frozen=True)
class ContextSpace:
    """Names, defaults, bounds, train ranges and evaluation lists of one env's context."""

    names: tuple[str, ...]  # e.g. ("gravity", "length")
    defaults: tuple[float, ...]
    lower: tuple[float, ...]  # physical lower bound of each dim
    strict: tuple[bool, ...]  # True: value must be > lower; False: >= lower
    train_lo: tuple[float, ...]
    train_hi: tuple[float, ...]
    interp_single: tuple[tuple[float, ...], ...]  # per dim (docs/method.md 10.2)
    extrap_single: tuple[tuple[float, ...], ...]
    interp_double: tuple[tuple[float, ...], ...]
    extrap_double: tuple[tuple[float, ...], ...]
    experts: tuple[tuple[float, ...], ...]  # 21 expert contexts (docs/method.md 10.5)

    @property
    def dim(self) -> int:
        return len(self.names)

    def normalize(self, context: Array) -> Array:
        """Physical [..., C] -> normalised [..., C]; the train range maps to [-1, 1]."""
        lo = jnp.asarray(self.train_lo, jnp.float32)
        hi = jnp.asarray(self.train_hi, jnp.float32)
        return 2.0 * (context - lo) / (hi - lo) - 1.0

    def validate(self, contexts: Any) -> np.ndarray:
        """Host-side check of [..., C] physical contexts; raises ValueError when non-physical."""
        c = np.asarray(contexts, np.float64)
        if c.shape[-1:] != (self.dim,):
            raise ValueError(
                f"context must have last dim {self.dim} ({', '.join(self.names)}), "
                f"got shape {c.shape}"
            )
        if not np.all(np.isfinite(c)):
            raise ValueError(f"non-finite context value in {c.reshape(-1, self.dim)}")
        for d, name in enumerate(self.names):
            v, lo = c[..., d], self.lower[d]
            bad = v <= lo if self.strict[d] else v < lo
            if np.any(bad):
                op = ">" if self.strict[d] else ">="
                raise ValueError(
                    f"non-physical context: {name}={float(v[bad].flat[0])} "
                    f"(must be {op} {lo})"
                )
        return c.astype(np.float32)

    def grid(self) -> tuple[np.ndarray, list[tuple[int, ...]]]:
        """The 84-context evaluation grid: contexts [G, C] and each point's `changed` dims."""
        d0, d1 = self.defaults
        pts, changed = [], []
        for g in self.interp_single[0] + self.extrap_single[0]:
            pts.append((g, d1))
            changed.append(() if np.isclose(g, d0) else (0,))
        for v in self.interp_single[1] + self.extrap_single[1]:
            if np.isclose(v, d1):
                continue
            pts.append((d0, v))
            changed.append((1,))
        for g in self.interp_double[0] + self.extrap_double[0]:
            for v in self.interp_double[1] + self.extrap_double[1]:
                if np.isclose(g, d0) or np.isclose(v, d1):
                    continue
                pts.append((g, v))
                changed.append((0, 1))
        return np.asarray(pts, np.float32), changed

    def inside(self, setting: str, contexts: np.ndarray) -> np.ndarray:
        """Per-dim inclusive 'inside the training range' mask [G, C] for a setting."""
        c = np.asarray(contexts, np.float64)
        lo = np.array(self.defaults, np.float64) - 1e-6
        hi = np.array(self.defaults, np.float64) + 1e-6
        dims = {"single_0": (0,), "single_1": (1,), "dual": (0, 1)}.get(setting, ())
        for d in dims:
            lo[d], hi[d] = self.train_lo[d] - 1e-9, self.train_hi[d] + 1e-9
        return (c >= lo) & (c <= hi)

    def regions(self, setting: str) -> list[str | None]:
        """Region of each grid point (I, E, I+E) for a training setting; None = not scored."""
        contexts, changed = self.grid()
        inside = self.inside(setting, contexts)
        out: list[str | None] = []
        for ins, ch in zip(inside, changed, strict=False):
            if setting in ("single_0", "single_1"):
                i = int(setting[-1])
                if ch not in ((), (i,)):
                    out.append(None)
                    continue
                out.append("I" if ins.all() else "E")
            elif setting == "dual":
                n_out = int((~ins).sum())
                out.append({0: "I", 1: "I+E", 2: "E"}[n_out])
            else:
                raise ValueError(
                    f"regions are defined for single_0|single_1|dual, not {setting!r}"
                )
        return out

    def sample_train(
        self, key: Array, setting: str, n: int = 100, specific: Any = None
    ) -> Array:
        """Seeded training contexts [n, C] for a setting (docs/method.md 10.1)."""
        default = jnp.asarray(self.defaults, jnp.float32)
        base = jnp.broadcast_to(default, (n, self.dim))
        if setting == "default":
            return base
        if setting == "specific":
            if specific is None:
                raise ValueError("setting=specific needs a context (env.context=g,l)")
            c = jnp.asarray(self.validate(specific), jnp.float32)
            return jnp.broadcast_to(c, (n, self.dim))
        lo = jnp.asarray(self.train_lo, jnp.float32)
        hi = jnp.asarray(self.train_hi, jnp.float32)
        u = jax.random.uniform(key, (n, self.dim), minval=lo, maxval=hi)
        if setting == "dual":
            return u
        if setting in ("single_0", "single_1"):
            d = int(setting[-1])
            return base.at[:, d].set(u[:, d])
        # The names a user may give are config.SETTINGS (experts expands to specific).
        raise ValueError(f"unknown setting {setting!r} for sample_train")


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
