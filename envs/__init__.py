"""Contextual MJX environments: ``make(name, ...)`` builds an episodic ``Env`` record."""

from __future__ import annotations

import contextlib as _contextlib
import io as _io

# mujoco.mjx prints "Failed to import warp" on machines without NVIDIA warp (we use
# impl="jax" everywhere); keep it out of the CLI's output.
with _contextlib.redirect_stdout(_io.StringIO()):
    import mujoco.mjx  # noqa: F401

NAMES = ("cartpole", "walker")


def make_physics(name: str, dynamics: str = "mjx", solver: str = "fast"):
    """Physics record of a named env (cartpole: dynamics=mjx|carl; walker: solver)."""
    if name == "cartpole":
        from envs import cartpole

        return cartpole.make_physics(dynamics)
    if name == "walker":
        from envs import walker

        return walker.make_physics(solver)
    raise ValueError(f"unknown env {name!r}; choose from {NAMES}")


def make(
    name: str,
    obs: str = "features",
    dynamics: str = "mjx",
    time_limit_terminal: bool = True,
    solver: str = "fast",
):
    """Episodic Env record for `name` with observations `obs` (features|pixels)."""
    from envs.episode import make_env

    if obs not in ("features", "pixels"):
        raise ValueError(f"obs must be features|pixels, got {obs!r}")
    return make_env(
        make_physics(name, dynamics, solver),
        pixels=obs == "pixels",
        time_limit_terminal=time_limit_terminal,
    )


def from_config(env_cfg):
    """The Env record that an EnvConfig names."""
    c = env_cfg
    return make(c.name, c.obs, c.dynamics, c.time_limit_terminal, c.solver)


def _module(name: str):
    """The env's module (imported on first use: walker's model build is slow)."""
    if name not in NAMES:
        raise ValueError(f"unknown env {name!r}; choose from {NAMES}")
    import importlib

    return importlib.import_module(f"envs.{name}")


def context_space(name: str):
    """ContextSpace of a named env, without building its model."""
    return _module(name).CONTEXTS


def max_return(name: str) -> float:
    """Highest possible episode return of a named env: reward <= 1 per agent step."""
    return float(_module(name).EPISODE_LENGTH)
