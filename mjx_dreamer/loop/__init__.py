"""Jitted programs over envs and agents: acting and episodes (rollout), replay, the
training loop, zero-shot evaluation, context inference and the dream programs."""
