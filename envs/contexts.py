"""The contexts of every env: names, defaults, physical bounds, train ranges, the
84-context evaluation grid and the expert contexts (docs/method.md section 10).

Plain data and numpy, no jax at import: the command-line checks (config, the scripts'
argument parsing) read the bounds and the expert set before jax starts. A context is a
float array ``[C]`` of physical values (C = 2 for both envs of the paper).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

# The context dims each training setting samples (default and specific: none).
VARIED = {"single_0": (0,), "single_1": (1,), "dual": (0, 1)}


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

    @property
    def unique_experts(self) -> list[tuple[float, ...]]:
        """The expert contexts without repeats, in their listed order ([20] of C)."""
        return list(dict.fromkeys(tuple(float(v) for v in c) for c in self.experts))

    def normalize(self, context):
        """Physical [..., C] -> normalised [..., C]; the train range maps to [-1, 1]."""
        import jax.numpy as jnp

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
        dims = VARIED.get(setting, ())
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

    def sample_train(self, key, setting: str, n: int = 100, specific: Any = None):
        """Seeded training contexts [n, C] for a setting (docs/method.md 10.1)."""
        import jax
        import jax.numpy as jnp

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


# CartPole (docs/method.md 9.1): gravity and pole length.
CARTPOLE = ContextSpace(
    names=("gravity", "length"),
    defaults=(9.8, 0.5),
    lower=(0.0, 0.0),
    strict=(True, True),
    train_lo=(4.9, 0.35),
    train_hi=(14.7, 0.75),
    interp_single=(
        (4.9, 7.35, 9.8, 12.25, 14.7),
        (0.4, 0.5, 0.6, 0.7),
    ),
    extrap_single=(
        (0.98, 1.715, 2.45, 3.185, 3.92, 15.68, 16.66, 17.64, 18.62, 19.6),
        (0.1, 0.15, 0.2, 0.25, 0.3, 0.8, 0.85, 0.9, 0.95, 1.0),
    ),
    interp_double=((4.9, 9.8, 14.7), (0.5, 0.7)),
    extrap_double=(
        (0.98, 2.45, 3.92, 15.68, 17.64, 19.6),
        (0.1, 0.2, 0.3, 0.8, 0.9, 1.0),
    ),
    experts=(
        *((g, 0.5) for g in (0.98, 2.45, 3.92, 4.9, 9.8, 14.7, 15.68, 17.64, 19.6)),
        *((9.8, v) for v in (0.1, 0.2, 0.3, 0.5, 0.7, 0.8, 0.9, 1.0)),
        (2.45, 0.2),
        (17.64, 0.2),
        (17.64, 0.9),
        (2.45, 0.9),
    ),
)

# Walker (docs/method.md 9.2): gravity and actuator strength.
_G_SINGLE_I = (4.9, 7.35, 9.81, 12.25, 14.7)
_G_SINGLE_E = (0.98, 1.715, 2.45, 3.185, 3.92, 15.68, 16.66, 17.64, 18.62, 19.6)
_G_DOUBLE_I = (4.9, 9.81, 14.7)
_G_DOUBLE_E = (0.98, 2.45, 3.92, 15.68, 17.64, 19.6)
_S_SINGLE_I = (0.5, 0.75, 1.0, 1.25, 1.5)
_S_SINGLE_E = (0.1, 0.2, 0.3, 0.4, 1.6, 1.7, 1.8, 1.9, 2.0)
_S_DOUBLE_I = (0.5, 1.0, 1.5)
_S_DOUBLE_E = (0.1, 0.3, 1.6, 1.8, 2.0)

WALKER = ContextSpace(
    names=("gravity", "actuator_strength"),
    defaults=(9.81, 1.0),
    lower=(0.0, 0.0),
    strict=(
        True,
        False,
    ),  # zero gravity is degenerate; zero strength is a valid context
    train_lo=(4.9, 0.5),
    train_hi=(14.7, 1.5),
    interp_single=(_G_SINGLE_I, _S_SINGLE_I),
    extrap_single=(_G_SINGLE_E, _S_SINGLE_E),
    interp_double=(_G_DOUBLE_I, _S_DOUBLE_I),
    extrap_double=(_G_DOUBLE_E, _S_DOUBLE_E),
    experts=tuple(
        [(g, 1.0) for g in (0.98, 2.45, 3.92, 4.9, 9.81, 14.7, 15.68, 17.64, 19.6)]
        + [(9.81, s) for s in (0.1, 0.3, 0.5, 1.0, 1.5, 1.6, 1.8, 2.0)]
        + [(2.45, 0.3), (17.64, 0.3), (17.64, 1.8), (2.45, 1.8)]
    ),
)

SPACES = {"cartpole": CARTPOLE, "walker": WALKER}


def space(name: str) -> ContextSpace:
    """ContextSpace of a named env."""
    if name not in SPACES:
        raise ValueError(f"unknown env {name!r}; choose from {tuple(SPACES)}")
    return SPACES[name]
