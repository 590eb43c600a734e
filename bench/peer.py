"""Our training update against the official DreamerV3 1.5.0's, alternated on one machine.

    bash bench/peer_setup.sh                      # once: the peer's own venv
    python bench/peer.py --pairs 5 --steps 3      # A/B/A/B, writes bench/results/peer-*.json
    python bench/peer.py --variant noynn:xla=--xla_cpu_experimental_ynn_fusion_type= ...
    python bench/peer.py --chunk 4 ...            # ours: 4 updates per XLA call
    python bench/peer.py --pairs 10 --steps 1 --settle 3 --peer-malloc \
        --variant "ours-system:env=MJX_DREAMER_MALLOC=system"   # like for like

Two long-lived worker processes are started and compiled once: the peer's train step
(bench/peer_step.py in the peer venv) and ours (this file with --worker, `env=walker
model=small`, one agent as the training program vmaps it). Each pair then times `steps`
warm updates of the peer and of ours, one after the other, and keeps the median of each;
the ratio of a pair is peer seconds / our seconds (> 1: ours is faster). Only pairs
measured in one run are compared. Both get a batch of 16 x 64 windows of random
inputs of the same shapes (24 vector inputs, 6 actions; ours also gets 2 context
inputs), float32, on the CPU.

Our workers re-exec with the caching allocator the CLI gets (mjx_dreamer/hostmem.py;
env=MJX_DREAMER_MALLOC=glibc or =system times one without); the peer runs as published,
and --peer-malloc adds a second peer worker with the same allocator. Every worker is
labelled with its allocator; a worker of ours whose allocator a peer worker shares gets
`like_for_like` in the summary (the pairs' ratios against that peer), beside the
ratio against the peer as published. Each timing records the load: the 1-minute load
average before it and the CPU seconds every other process used during it.

--variant NAME:xla=FLAGS:env=K=V,...:OVERRIDES adds another of our workers (extra XLA
flags, environment variables, config overrides), alternated in each pair as well;
env=MJX_DREAMER_ROOT=DIR times the package in DIR (e.g. `git archive` of an older
commit) instead of this checkout's.
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# This checkout's option framework reads the command line, also in a worker that times
# another checkout (use_package_root).
sys.path.insert(0, ROOT)
from bench.common import cpu_seconds, defaults_then, parse_options  # noqa: E402
from mjx_dreamer.config.options import opt  # noqa: E402

PEER_VENV = os.environ.get(
    "PEER_VENV", os.path.expanduser("~/.cache/mjx_dreamer_peer/venv")
)


def use_package_root() -> None:
    """A worker may time another checkout of the package (e.g. the code before a
    change): MJX_DREAMER_ROOT=DIR imports mjx_dreamer and envs from DIR from here on
    (the command line was read with this checkout's option framework)."""
    other = os.environ.get("MJX_DREAMER_ROOT")
    if not other:
        return
    for name in [m for m in sys.modules if m.split(".")[0] in ("mjx_dreamer", "envs")]:
        del sys.modules[name]
    sys.path.insert(0, other)


def say(out, obj: dict) -> None:
    out.write("@@ " + json.dumps(obj) + "\n")
    out.flush()


def ours_worker(batch: int, length: int, chunk: int, overrides: list[str]) -> None:
    """Our side of the protocol of bench/peer_step.py (steps N / profile DIR / quit).

    chunk 0: one update per XLA call; chunk K: K updates in one jitted scan per call,
    as the training program runs them (mjx_dreamer/train_loop.py), timed per update.
    """
    out, sys.stdout = sys.stdout, sys.stderr
    from mjx_dreamer.loop.sharding import use_host_devices

    use_host_devices()  # as bench/train.py and the CLI
    import jax
    import jax.numpy as jnp
    import numpy as np

    import envs
    from mjx_dreamer import config as C
    from mjx_dreamer.agent.dreamer import make_agent
    from mjx_dreamer.agent.transition import Transition
    from mjx_dreamer.loop.sharding import over_agents

    t0 = time.time()
    shape = [f"train.batch={batch}", f"train.length={length}"]
    cfg = C.parse(defaults_then(["env=walker", "model=small", *shape], overrides))
    env = envs.from_config(cfg.env)
    agent = make_agent(
        cfg.model,
        cfg.mode,
        env.obs_size,
        env.action_size,
        env.discrete,
        env.pixels,
        env.contexts.dim,
    )
    rng = np.random.default_rng(0)
    G, B, T = 1, batch, length  # one agent, vmapped as the training program runs it
    is_first = np.zeros((G, B, T), bool)
    is_first[:, :, 0] = True
    batch_ = Transition(
        obs=rng.normal(size=(G, B, T, env.obs_size)).astype(np.float32),
        image=np.zeros((G, B, T, 0), np.uint8),
        action=rng.uniform(-1, 1, (G, B, T, env.action_size)).astype(np.float32),
        reward=rng.uniform(0, 1, (G, B, T)).astype(np.float32),
        is_first=is_first,
        is_last=np.zeros((G, B, T), bool),
        is_terminal=np.zeros((G, B, T), bool),
        context=rng.uniform(-1, 1, (G, B, T, env.contexts.dim)).astype(np.float32),
    )
    batch_ = jax.device_put(batch_)
    init = over_agents(agent.init, None)
    state = init(jax.random.split(jax.random.PRNGKey(0), G))
    if chunk:

        def updates(state, batch, key):  # K updates on the batch, one per key
            def body(state, k):
                return agent.update(state, batch, k)[0], None

            state, _ = jax.lax.scan(body, state, jax.random.split(key, chunk))
            return state, {}

        update = over_agents(updates, None, donate=True)
    else:
        update = over_agents(agent.update, None, donate=True)
    keys = jax.random.split(jax.random.PRNGKey(1), G)

    def step() -> tuple[float, dict]:
        """One timed update -> (seconds, its minor page faults and sys / user CPU s)."""
        nonlocal state, keys
        r0, t = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
        state, metrics = update(state, batch_, keys)
        jax.block_until_ready((state, metrics))
        dt, r1 = time.perf_counter() - t, resource.getrusage(resource.RUSAGE_SELF)
        keys = jax.vmap(lambda k: jax.random.split(k)[0])(keys)
        n = max(1, chunk)  # per update
        return dt / n, {
            "minor_faults": (r1.ru_minflt - r0.ru_minflt) / n,
            "sys_s": (r1.ru_stime - r0.ru_stime) / n,
            "user_s": (r1.ru_utime - r0.ru_utime) / n,
        }

    step()
    step()
    count = lambda tree: int(sum(np.prod(x.shape[1:]) for x in jax.tree.leaves(tree)))
    say(
        out,
        {
            "ready": True,
            "compile_s": time.time() - t0,
            "obs": env.obs_size,
            "context": env.contexts.dim,
            "params": {
                "wm": count(state.wm),
                "actor": count(state.actor),
                "critic": count(state.critic),
            },
            "versions": {"jax": jax.__version__},
            "xla_flags": os.environ.get("XLA_FLAGS", ""),
            "overrides": overrides,
            "updates_per_call": max(1, chunk),
            "dtype": str(jnp.float32.dtype),
        },
    )
    for line in sys.stdin:
        cmd = line.split()
        if not cmd or cmd[0] == "quit":
            break
        if cmd[0] == "steps":
            runs = [step() for _ in range(int(cmd[1]))]
            say(out, {"times": [t for t, _ in runs], "usage": [u for _, u in runs]})
        elif cmd[0] == "profile":
            with jax.profiler.trace(cmd[1]):
                step()
            say(out, {"trace": cmd[1]})


class Worker:
    """One long-lived timing process speaking the '@@' line protocol."""

    def __init__(self, name: str, argv: list[str], env: dict, log: str):
        self.name, self.log = name, open(log, "w")
        self.proc = subprocess.Popen(
            argv,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self.log,
            env=env,
            text=True,
            cwd=ROOT,
        )

    def read(self) -> dict:
        for line in self.proc.stdout:
            if line.startswith("@@ "):
                return json.loads(line[3:])
        raise RuntimeError(f"{self.name} worker ended; see {self.log.name}")

    def ask(self, cmd: str) -> dict:
        self.proc.stdin.write(cmd + "\n")
        self.proc.stdin.flush()
        return self.read()

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.stdin.write("quit\n")
            self.proc.stdin.close()
            self.proc.wait(timeout=60)


def parse_variant(spec: str, chunk: int = 0) -> tuple[str, str, dict, list[str], int]:
    """NAME[:xla=FLAGS][:env=K=V,K=V][:chunk=K][:OVERRIDE ...] -> (name, xla, env,
    overrides, chunk); chunk defaults to the command line's --chunk."""
    name, *parts = spec.split(":")
    xla, env, overrides = "", {}, []
    for p in parts:
        if p.startswith("xla="):
            xla = p[4:]
        elif p.startswith("env="):
            env.update(kv.split("=", 1) for kv in p[4:].split(",") if kv)
        elif p.startswith("chunk="):
            chunk = int(p[6:])
        elif p:
            overrides += p.split()
    return name, xla, env, overrides, chunk


def allocator(name: str, env: dict) -> str:
    """The allocator a worker runs with: the peers' by --peer-malloc, ours by
    MJX_DREAMER_MALLOC (unset: mimalloc where installed, as the CLI)."""
    from mjx_dreamer.run import hostmem

    if name == "peer":
        return "system"
    choice = env.get(hostmem.CHOICE, "auto")
    if choice in ("auto", "mimalloc"):
        return "mimalloc" if hostmem.mimalloc_library() else "glibc"
    return choice


def machine() -> dict:
    cpu = ""
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(x.split(":", 1)[1].strip() for x in f if "model name" in x)
    except (OSError, StopIteration):
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "load_avg_at_start": os.getloadavg(),
    }


@dataclasses.dataclass(frozen=True)
class Options:
    worker: bool = opt(
        False,
        "run as one of our timed workers (this script starts them; stdin: "
        "steps N / profile DIR / quit)",
    )
    settle: float = opt(
        0.0, "seconds of idle machine before each worker's timed updates"
    )
    pairs: int = opt(5, "timed pairs (the order alternates)")
    steps: int = opt(3, "warm updates per timing")
    batch: int = opt(16, "windows per update")
    length: int = opt(64, "steps per window")
    variant: tuple[str, ...] = opt(
        (),
        "NAME[:xla=FLAGS][:env=K=V,K=V][:chunk=K][:OVERRIDE ...]: another of our "
        "workers; repeat for more",
    )
    chunk: int = opt(
        0,
        "our workers run K updates per XLA call (a jitted scan, as the training "
        "program does) and report the time per update; a variant's chunk=K overrides",
    )
    peer_malloc: bool = opt(
        False,
        "also time the peer with the allocator our workers get "
        "(mjx_dreamer/hostmem.py: mimalloc, else glibc's huge-page tunable)",
    )
    profile: str = opt("", "folder for jax.profiler traces")
    out: str = opt(os.path.join(ROOT, "bench", "results"), "folder of the JSON")
    suffix: str = opt("", "appended to the JSON file name")
    logs: str = opt(
        os.path.join(tempfile.gettempdir(), "mjx_dreamer_peer_logs"),
        "the workers' stderr",
    )


def main() -> None:
    got = parse_options(Options, None, __doc__, rest=True, repeated=("variant",))
    args, base_overrides = got.options, got.rest
    use_package_root()
    if args.worker:
        from mjx_dreamer.run.hostmem import use_fast_malloc

        use_fast_malloc()  # as the CLI (MJX_DREAMER_MALLOC=glibc / system: without)
        return ours_worker(args.batch, args.length, args.chunk, base_overrides)
    peer_py = os.path.join(PEER_VENV, "bin", "python")
    if not os.path.exists(peer_py):
        print(
            f"error: no peer venv at {PEER_VENV}; run bash bench/peer_setup.sh",
            file=sys.stderr,
        )
        sys.exit(2)
    from mjx_dreamer import config as C

    try:
        C.parse(defaults_then(["env=walker", "model=small"], base_overrides))
        variants = [("ours", "", {}, base_overrides, args.chunk)] + [
            parse_variant(v, args.chunk) for v in args.variant
        ]
        for v in variants[1:]:
            C.parse(
                defaults_then(["env=walker", "model=small"], [*base_overrides, *v[3]])
            )
    except Exception as e:  # a bad override: one line, before any compile
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)

    from bench.common import git_commit
    from mjx_dreamer.run import hostmem

    logs = args.logs
    os.makedirs(logs, exist_ok=True)
    # The peer runs as published: no XLA flags and no malloc settings of ours.
    drop = ("XLA_FLAGS", "GLIBC_TUNABLES", "LD_PRELOAD", hostmem.CHOICE)
    base_env = {
        k: v
        for k, v in os.environ.items()
        if k not in drop and not k.startswith("MIMALLOC_")
    }
    size = [str(args.batch), str(args.length)]
    peer_cmd = [peer_py, os.path.join(ROOT, "bench", "peer_step.py"), *size]
    specs = [("peer", peer_cmd, {**base_env, "PYTHONPATH": ""})]
    if args.peer_malloc:  # the peer with the allocator our entry points set
        lib = hostmem.mimalloc_library()
        glibc, mode = hostmem.glibc_version(), hostmem.thp_mode()
        env = hostmem.malloc_env(base_env, lib, glibc, mode)
        specs.append(("peer-malloc", peer_cmd, {**(env or base_env), "PYTHONPATH": ""}))
    for name, xla, env, overrides, chunk in variants:
        cmd = [sys.executable, os.path.abspath(__file__), "--worker"]
        cmd += ["--batch", size[0], "--length", size[1], "--chunk", str(chunk)]
        e = {**base_env, **env}
        if xla:
            e["XLA_FLAGS"] = xla
        specs.append((name, cmd + base_overrides + overrides, e))
    mallocs = {name: allocator(name, env) for name, _, env in specs}
    peers = {mallocs[n]: n for n in ("peer", "peer-malloc") if n in mallocs}
    # Each of our workers against the peer that runs with its allocator, where timed.
    same_malloc = {
        n: peers[m]
        for n, m in mallocs.items()
        if n not in peers.values() and m in peers
    }
    # Started and compiled one at a time, so each compile has the machine to itself.
    workers, ready = [], {}
    for name, argv, env in specs:
        w = Worker(name, argv, env, os.path.join(logs, f"{name}.log"))
        workers.append(w)
        ready[name] = w.read()
        print(f"{name}: ready after {ready[name]['compile_s']:.0f} s", flush=True)
    pairs = []
    try:
        for i in range(args.pairs):
            row = {}
            order = workers if i % 2 == 0 else workers[::-1]  # A B / B A
            for w in order:
                time.sleep(args.settle)
                load1 = os.getloadavg()[0]
                busy, own = cpu_seconds(), cpu_seconds(w.proc.pid)
                reply = w.ask(f"steps {args.steps}")
                others = cpu_seconds() - busy - (cpu_seconds(w.proc.pid) - own)
                times = reply["times"]
                row[w.name] = {
                    "times_s": times,
                    "median_s": statistics.median(times),
                    # What else ran: the 1-min load average before, and the CPU
                    # seconds of every other process during the timed updates.
                    "load": {"load1_before": load1, "others_cpu_s": round(others, 2)},
                }
                # Only our workers report usage (the peer's step script does not).
                if "usage" in reply:
                    row[w.name]["usage"] = reply["usage"]
            for w in workers[1:]:
                row[f"ratio_{w.name}"] = (
                    row["peer"]["median_s"] / row[w.name]["median_s"]
                )
            for w in workers:  # like for like: the peer with the same allocator
                twin = same_malloc.get(w.name)
                if twin and twin != "peer":
                    row[f"ratio_{w.name}_vs_{twin}"] = (
                        row[twin]["median_s"] / row[w.name]["median_s"]
                    )
            pairs.append(row)
            print(
                f"pair {i}: "
                + "  ".join(
                    f"{w.name} {row[w.name]['median_s']:.2f} s" for w in workers
                )
                + "  "
                + "  ".join(
                    f"{k} {v:.2f}" for k, v in row.items() if k.startswith("ratio")
                ),
                flush=True,
            )
        if args.profile:
            for w in workers:
                w.ask(f"profile {os.path.abspath(os.path.join(args.profile, w.name))}")
    finally:
        for w in workers:
            w.close()
    if not pairs:
        return
    summary = {}
    for w in workers:
        med = statistics.median(p[w.name]["median_s"] for p in pairs)
        summary[w.name] = {"median_update_s": med, "updates_per_s": 1.0 / med}
        summary[w.name]["allocator"] = mallocs[w.name]
        summary[w.name]["others_cpu_s_median"] = statistics.median(
            p[w.name]["load"]["others_cpu_s"] for p in pairs
        )
        if w.name != "peer":
            ratios = [p[f"ratio_{w.name}"] for p in pairs]
            summary[w.name]["median_ratio_vs_peer"] = statistics.median(ratios)
            summary[w.name]["ratio_range"] = [min(ratios), max(ratios)]
        twin = same_malloc.get(w.name)
        if twin:  # the like-for-like figure: both sides with one allocator
            key = f"ratio_{w.name}" if twin == "peer" else f"ratio_{w.name}_vs_{twin}"
            ratios = [p[key] for p in pairs]
            summary[w.name]["like_for_like"] = {
                "against": twin,
                "allocator": mallocs[w.name],
                "median_ratio": statistics.median(ratios),
                "ratio_range": [min(ratios), max(ratios)],
                "pairs": len(ratios),
            }
    date = time.strftime("%Y-%m-%d")
    record = {
        "command": "python " + " ".join(sys.argv),
        "commit": git_commit(),
        "date": date,
        "machine": machine(),
        "what": (
            "warm train-step time, official DreamerV3 1.5.0 (peer) vs ours, config small, "
            f"vector walker, batch {args.batch} x {args.length}, float32, CPU; each pair "
            f"times {args.steps} updates of each worker back to back (order alternating); "
            "ratio = peer s / ours s (peer-malloc: the peer with our allocator); "
            "like_for_like: against the peer worker with the same allocator"
        ),
        "workers": {
            w.name: {**ready[w.name], "argv": w.proc.args[1:]} for w in workers
        },
        "variants": {
            n: {"xla": x, "env": e, "overrides": o} for n, x, e, o, _ in variants
        },
        "pairs": pairs,
        "summary": summary,
    }
    path = os.path.join(args.out, f"peer{args.suffix}-cpu-{date}.json")
    with open(path, "w") as f:
        json.dump(record, f, indent=1)
    for name, s in summary.items():
        extra = f"  ratio {s['median_ratio_vs_peer']:.2f}" if name != "peer" else ""
        if "like_for_like" in s:
            f = s["like_for_like"]
            lo, hi = f["ratio_range"]
            extra += (
                f"  like for like ({f['allocator']}, vs {f['against']}) "
                f"{f['median_ratio']:.2f} ({lo:.2f}-{hi:.2f})"
            )
        print(f"{name} [{s['allocator']}]: {s['updates_per_s']:.3f} updates/s{extra}")
    print("wrote", path)


if __name__ == "__main__":
    main()
