"""Exit 0 once every agent's chunk return in a run's metrics.jsonl has reached a target.

usage: python -m bench.hit <metrics.jsonl> <target>   (prints the env steps of each first hit)
"""

import json
import math
import sys


def first_hits(path: str, target: float) -> list[float | None]:
    """Env steps at which each agent's mean episode return of a chunk first reached target."""
    hits: list[float | None] = []
    try:
        lines = open(path).read().splitlines()
    except OSError:  # the run has not written its first chunk yet
        return hits
    for line in lines:
        try:
            row = json.loads(line)
        except json.JSONDecodeError:  # a line being written
            continue
        if row.get("phase") != "train":
            continue
        rets = row.get("per_agent", {}).get("env/return") or []
        hits += [None] * (len(rets) - len(hits))
        for i, r in enumerate(rets):
            ok = r is not None and not math.isnan(r) and r >= target
            if ok and hits[i] is None:
                hits[i] = row["env_steps"]
    return hits


if __name__ == "__main__":
    h = first_hits(sys.argv[1], float(sys.argv[2]))
    done = bool(h) and all(x is not None for x in h)
    if done:
        print(f"every agent reached {sys.argv[2]}: first at env steps {h}")
    sys.exit(0 if done else 1)
