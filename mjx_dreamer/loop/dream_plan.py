"""What to dream: the factual contexts, the conditioning ones and their pairs (numpy, no
jax: dream.py checks a plan before jax starts)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


def parse_contexts(spec: str, space, dim: int) -> np.ndarray:
    """'0.1,1.0' (values of dim, others default) or '9.8:0.1,...' (full) -> [K, C]."""
    out = []
    for item in (s.strip() for s in spec.split(",")):
        if not item:
            continue
        try:
            vals = [float(v) for v in item.split(":")]
        except ValueError:
            raise ValueError(f"context {item!r} is not a number or g:l") from None
        if len(vals) == 1:
            vals = [vals[0] if i == dim else v for i, v in enumerate(space.defaults)]
        out.append(vals)
    if not out:
        raise ValueError(f"no context in {spec!r}")
    return space.validate(np.asarray(out))


class Plan(NamedTuple):
    """What to dream: physical contexts and (factual f, conditioning k) index pairs."""

    factual: np.ndarray  # [F, C]
    conds: np.ndarray  # [K, C] factual first, then the counterfactual extras
    pairs: tuple[tuple[int, int], ...]  # every f with every k ('none': k == f only)
    episodes: int
    post_steps: int
    steps: int


def make_plan(
    space,
    contexts: str = "0.1,1.0",
    counterfactual: str = "",
    dim: str = "",
    episodes: int = 2,
    post_steps: int = 5,
    steps: int = 100,
) -> Plan:
    """Validated Plan from the CLI strings (dim: name or index, default the last)."""
    if post_steps < 1 or steps <= post_steps or episodes < 1:
        raise ValueError("need post_steps >= 1, steps > post_steps and episodes >= 1")
    idx = [str(i) for i in range(space.dim)]
    if dim and dim not in space.names and dim not in idx:
        raise ValueError(f"dim={dim!r} is not one of {list(space.names)} (or an index)")
    d = space.names.index(dim) if dim in space.names else int(dim or space.dim - 1)
    factual = parse_contexts(contexts, space, d)
    conds = list(factual)
    if counterfactual not in ("", "none"):
        conds += list(parse_contexts(counterfactual, space, d))
    conds = np.asarray(list(dict.fromkeys(tuple(map(float, c)) for c in conds)))
    keep = lambda f, k: counterfactual != "none" or np.allclose(conds[k], factual[f])
    F, K = len(factual), len(conds)
    pairs = tuple((f, k) for f in range(F) for k in range(K) if keep(f, k))
    return Plan(factual, conds.astype(np.float32), pairs, episodes, post_steps, steps)
