"""The package's layers: no import circles, each layer imports only those below it, and
what the scripts need before jax starts imports without jax."""

import ast
import os
import subprocess
import sys

import pytest
from conftest import ROOT

PKG = os.path.join(ROOT, "mjx_dreamer")
# Lowest first: a module may import its own layer and the ones before it (envs/ is
# below them all and imports none of them).
LAYERS = ("config", "agent", "loop", "run", "analysis", "cli")
# What the entry scripts read while they check their input, before jax starts.
JAX_FREE = (
    "envs.contexts",
    "mjx_dreamer.config",
    "mjx_dreamer.config.help",
    "mjx_dreamer.config.specs",
    "mjx_dreamer.agent.context",
    "mjx_dreamer.loop.dream_plan",
    "mjx_dreamer.run.files",
    "mjx_dreamer.run.checkpoint",
    "mjx_dreamer.run.rundir",
    "mjx_dreamer.cli.common",
    "mjx_dreamer.cli.train",
    "mjx_dreamer.cli.eval",
    "mjx_dreamer.cli.dream",
    "mjx_dreamer.cli.report",
    "mjx_dreamer.cli.study",
)


def modules() -> dict[str, str]:
    """{dotted module name: path} of every module of the package."""
    out = {}
    for base, _, names in os.walk(PKG):
        for n in names:
            if n.endswith(".py"):
                rel = os.path.relpath(os.path.join(base, n), ROOT)[:-3]
                name = rel.replace(os.sep, ".").removesuffix(".__init__")
                out[name] = os.path.join(base, n)
    return out


def imports(path: str, known: set[str]) -> set[str]:
    """The package modules a file imports, at any depth of its code."""
    out = set()
    for node in ast.walk(ast.parse(open(path).read())):
        if isinstance(node, ast.ImportFrom) and node.module:
            for a in node.names:
                full = f"{node.module}.{a.name}"
                out.add(full if full in known else node.module)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return {m for m in out if m in known}


def layer(name: str) -> int:
    parts = name.split(".")
    return LAYERS.index(parts[1]) if len(parts) > 1 and parts[1] in LAYERS else -1


def test_each_layer_imports_only_the_layers_below_it():
    mods = modules()
    assert len(mods) > 40
    assert all(layer(m) >= 0 for m in mods if m != "mjx_dreamer"), sorted(mods)
    bad = [
        (m, d)
        for m, path in mods.items()
        for d in imports(path, set(mods))
        if layer(d) > layer(m)
    ]
    assert not bad, bad


def test_no_import_circles():
    mods = modules()
    graph = {m: imports(p, set(mods)) - {m} for m, p in mods.items()}
    state: dict[str, int] = {}  # 1: on the path, 2: done

    def visit(m, path):
        state[m] = 1
        for d in sorted(graph[m]):
            if d.startswith(m + "."):  # a package's own submodules
                continue
            if state.get(d) == 1:
                raise AssertionError(" -> ".join([*path, m, d]))
            if d not in state:
                visit(d, [*path, m])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [])


def test_envs_import_nothing_of_the_agent_package():
    for base, _, names in os.walk(os.path.join(ROOT, "envs")):
        for n in names:
            if n.endswith(".py"):
                text = open(os.path.join(base, n)).read()
                assert "mjx_dreamer" not in text, n


def test_the_scripts_input_checks_import_no_jax():
    code = (
        "import importlib, sys\n"
        f"for m in {JAX_FREE!r}: importlib.import_module(m)\n"
        "bad = [m for m in ('jax', 'flax', 'mujoco') if m in sys.modules]\n"
        "assert not bad, bad\n"
    )
    r = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr[-2000:]


@pytest.mark.slow  # one interpreter per module: pytest -m slow (CI runs it)
def test_every_module_imports_alone():
    for m in sorted(modules()):
        r = subprocess.run(
            [sys.executable, "-c", f"import {m}"],
            cwd=ROOT,
            capture_output=True,
            text=True,
        )
        assert r.returncode == 0, (m, r.stderr[-2000:])
