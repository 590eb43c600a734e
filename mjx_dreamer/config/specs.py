"""The one agent order of a run: who each agent of a batch is (no jax).

Every reader of a run's per-agent arrays (training metrics' ``per_agent`` lists,
checkpoint leaves [G, ...], eval rows, study.json's convergence, dreams' agent=) indexes
agents in this order: setting-major, then seed, and for ``setting=experts`` the env's
unique expert contexts (docs/method.md 10.5; those of part ``expert_part=i,n``) within
each seed.
"""

from __future__ import annotations

from typing import NamedTuple

from envs import contexts
from mjx_dreamer import config as C


class AgentSpec(NamedTuple):
    """Who one agent of a batch is: its training setting, seed label and context."""

    setting: str  # default | single_0 | single_1 | dual | specific
    seed: int
    context: tuple[float, ...] | None  # the single context of setting=specific


def expert_part(
    space: contexts.ContextSpace, part: tuple[int, ...] = ()
) -> list[tuple[float, ...]]:
    """Part i of n of space.unique_experts, contiguous in their order (all if empty)."""
    ctx = space.unique_experts
    if not part:
        return ctx
    i, n = part
    return ctx[(i - 1) * len(ctx) // n : i * len(ctx) // n]


def agent_specs(cfg: C.Config, space: contexts.ContextSpace | None = None):
    """Every agent of the batch [G] as AgentSpec (space: the env's, by default)."""
    space = space or contexts.space(cfg.env.name)
    specs = []
    for setting in cfg.setting:
        for seed in cfg.seeds:
            if setting == "experts":  # one agent per unique expert context (of a part)
                specs += [
                    AgentSpec("specific", seed, c)
                    for c in expert_part(space, cfg.expert_part)
                ]
            elif setting == "specific":
                specs.append(AgentSpec(setting, seed, tuple(cfg.env.context)))
            else:
                specs.append(AgentSpec(setting, seed, None))
    return specs
