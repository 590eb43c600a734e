"""Contextual MJX environments: ``make(name, ...)`` builds an episodic ``Env`` record."""

from __future__ import annotations

import contextlib as _contextlib
import io as _io

from envs import contexts as _contexts

NAMES = tuple(_contexts.SPACES)


def import_mjx():
    """mujoco.mjx, imported quietly: without NVIDIA warp it prints "Failed to import
    warp" (we use impl="jax" everywhere), kept out of the CLI's output. Not imported with
    the package, so that envs.contexts reads without jax."""
    with _contextlib.redirect_stdout(_io.StringIO()):
        import mujoco.mjx

    return mujoco.mjx


def make_physics(name: str, dynamics: str = "mjx", solver: str = "fast"):
    """Physics record of a named env (cartpole: dynamics=mjx|carl; walker: solver)."""
    import_mjx()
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
    import_mjx()
    import importlib

    return importlib.import_module(f"envs.{name}")


def context_space(name: str):
    """ContextSpace of a named env, without building its model (no jax)."""
    return _contexts.space(name)


def max_return(name: str) -> float:
    """Highest possible episode return of a named env: reward <= 1 per agent step."""
    return float(_module(name).EPISODE_LENGTH)
