"""The frozen config tree of a training run, its derived sizes and its validation (no jax).

Every key's meaning and allowed range are metadata of its field (config/options.py);
the presets that overlay the defaults are in config/presets.py, the ``key=value``
command line in config/argv.py and config.json in config/serial.py.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Literal

from envs import contexts as env_contexts
from mjx_dreamer.config.options import (
    NONNEG,
    POS,
    UNIT,
    UNIT_OPEN,
    Check,
    ConfigError,
    at_least,
    between,
    check,
    did_you_mean,
    opt,
)

ENV_BUDGET = {"cartpole": 50_000, "walker": 500_000}
MAX_STEPS = 10**9  # env steps per agent: 2000 times the paper's longest budget
MAX_SEED = 2**32 - 1  # a seed label is a uint32 PRNG key
SEED_LABELS = (0, 42, 1337, 13, 71, 1994, 1997, 908, 2102, 3)
SEED_SET_STRIDE = 10_000  # seed set k >= 1: labels k * 10000 + 0..9 (none in set 0)
# Seeds of the experts and of the random baseline, whatever seeds a run has.
RANDOM_SEEDS = SEED_LABELS[:5]


def seed_labels(seed_set: int, n: int) -> tuple[int, ...]:
    """The first n labels of a disjoint seed set: set 0 is the paper's (docs/method.md
    10.7), set k >= 1 is k * SEED_SET_STRIDE + 0..n-1, so no two sets share a label."""
    if seed_set == 0:
        return SEED_LABELS[:n]
    return tuple(seed_set * SEED_SET_STRIDE + i for i in range(n))


def seed_set_of(label: int) -> int | None:
    """The seed set a label belongs to, None for a label of no set."""
    if label in SEED_LABELS:
        return 0
    k, i = divmod(int(label), SEED_SET_STRIDE)
    return k if k >= 1 and i < len(SEED_LABELS) else None


@dataclass(frozen=True)
class EnvConfig:
    name: Literal["cartpole", "walker"] = opt(
        "cartpole", "environment (env= is the preset that sets it; above)"
    )
    obs: Literal["features", "pixels"] = opt(
        "features", "observations (alias obs; above)"
    )
    num_envs: int = opt(4, "parallel envs per agent", POS)
    time_limit_terminal: bool = opt(
        True, "the time-limit step counts as terminal (as the authors ran)"
    )
    dynamics: Literal["mjx", "carl"] = opt(
        "mjx", "CartPole only: our MJCF model (mjx) or CARL's analytic step (carl)"
    )
    solver: Literal["fast", "dm_control"] = opt(
        "fast",
        "Walker only: fast (2 / 5 solver iterations, MJX speed tuning) or dm_control (10 / 20 with eulerdamp: dm_control's stepping)",
    )
    num_contexts: int = opt(
        100, "training contexts sampled per seed (sampled settings)", POS
    )
    context: tuple[float, ...] = opt(
        (), "the context of setting=specific, e.g. 9.8,0.5 (physical units)"
    )


@dataclass(frozen=True)
class ModelConfig:
    deter: int = opt(512, "GRU (deterministic state) units of the RSSM", POS)
    hidden: int = opt(
        512, "hidden units of the RSSM's input and prior / posterior layers", POS
    )
    stoch: int = opt(32, "stochastic latents of the RSSM", POS)
    classes: int = opt(32, "classes per stochastic latent", POS)
    enc_layers: int = opt(5, "vector encoder MLP layers", NONNEG)
    enc_units: int = opt(1024, "vector encoder MLP units", POS)
    dec_layers: int = opt(5, "vector decoder MLP layers", NONNEG)
    dec_units: int = opt(1024, "vector decoder MLP units", POS)
    head_layers: int = opt(
        2, "MLP layers of the reward, continue, actor and critic heads", NONNEG
    )
    head_units: int = opt(512, "MLP units of those heads", POS)
    cnn_depth: int = opt(
        32, "channels of the first image encoder / last decoder layer", POS
    )
    bins: int = opt(255, "twohot bins of the reward and critic heads", at_least(2))
    unimix: float = opt(
        0.01, "uniform mix into the latent and discrete action distributions", UNIT_OPEN
    )
    free_bits: float = opt(
        1.0, "KL free bits (nats, on the KL summed over latents)", NONNEG
    )
    dyn_scale: float = opt(
        0.5, "loss scale of the dynamics KL (trains the prior)", NONNEG
    )
    rep_scale: float = opt(
        0.1, "loss scale of the representation KL (trains the posterior)", NONNEG
    )
    horizon: int = opt(15, "imagination steps per update", POS)
    discount_horizon: float = opt(333.0, "1 / (1 - discount)", at_least(1))
    lam: float = opt(0.95, "lambda of the lambda-returns", UNIT)
    actor_entropy: float = opt(0.0003, "actor entropy bonus", NONNEG)
    actor_min_std: float = opt(0.1, "continuous actions: lowest std", POS)
    actor_max_std: float = opt(1.0, "continuous actions: highest std", POS)
    slow_critic_fraction: float = opt(
        0.02,
        "EMA fraction of the slow critic per update",
        Check(lambda v: 0 < v <= 1, "in (0, 1]"),
    )
    slow_critic_reg: float = opt(
        1.0, "weight of the critic's loss towards the slow critic", NONNEG
    )
    retnorm_decay: float = opt(0.99, "EMA decay of the return percentiles", UNIT_OPEN)
    retnorm_limit: float = opt(
        1.0, "returns are divided by max(limit, P_hi - P_lo)", POS
    )
    retnorm_lo: float = opt(
        5.0, "lower return percentile", between(0, 100, "a percentile in [0, 100]")
    )
    retnorm_hi: float = opt(
        95.0, "upper return percentile", between(0, 100, "a percentile in [0, 100]")
    )
    model_lr: float = opt(0.0001, "world model Adam learning rate", POS)
    model_eps: float = opt(1e-08, "world model Adam epsilon", POS)
    model_clip: float = opt(1000.0, "world model gradient global-norm clip", POS)
    actor_lr: float = opt(3e-05, "actor Adam learning rate", POS)
    actor_eps: float = opt(1e-05, "actor Adam epsilon", POS)
    actor_clip: float = opt(100.0, "actor gradient global-norm clip", POS)
    critic_lr: float = opt(3e-05, "critic Adam learning rate", POS)
    critic_eps: float = opt(1e-05, "critic Adam epsilon", POS)
    critic_clip: float = opt(100.0, "critic gradient global-norm clip", POS)
    compute_dtype: Literal["float32", "bfloat16"] = opt(
        "float32", "dtype of the network matmuls (parameters stay float32)"
    )
    # Fewer, longer loop bodies cut per-iteration launch and sync costs on a GPU.
    scan_unroll: int = opt(
        1, "steps per loop iteration of the RSSM scans (same math)", POS
    )
    onehot_gather: Literal["auto", "on", "off"] = opt(
        "auto", "z W of the one-hot latent as row gathers (auto: CPU, f32)"
    )
    # Off by default: with it, an agent trained in a batch drifts from the same agent
    # trained alone beyond rounding level (docs/benchmarks.md, section 9.4).
    observe_taps: Literal["on", "off"] = opt(
        "off", "observe-scan weight gradients once after the scan (faster; off)"
    )
    counterfactual_fraction: float = opt(
        0.0, "crssm: share of imagination starts in sampled contexts", UNIT
    )

    @property
    def discount(self) -> float:
        return 1.0 - 1.0 / self.discount_horizon


@dataclass(frozen=True)
class TrainConfig:
    steps: int = opt(
        0,
        "env steps per agent over all its envs, prefill included; 0 = the paper's budget (50k CartPole, 500k Walker)",
        between(0, MAX_STEPS, f">= 0 and <= {MAX_STEPS:.0e} (0 = the paper's budget)"),
    )
    batch: int = opt(16, "replay windows per update (B)", POS)
    length: int = opt(64, "steps per replay window (T)", POS)
    train_ratio: float = opt(512.0, "replayed steps per env step", POS)
    replay_capacity: int = opt(
        0,
        "replay rows per agent; 0 = every row the run writes",
        at_least(0, ">= 0 (0 = every row the run writes)"),
    )
    prefill: int = opt(
        1024, "replay windows of random-policy data before learning", POS
    )
    chunk_iters: int = opt(
        250, "env iterations per jitted chunk (one log line each)", POS
    )
    checkpoint_every: int = opt(4, "chunks (not env steps) between checkpoints", POS)
    deterministic_eval: bool = opt(
        False, "dream.py acts with the actor's mode by default"
    )


@dataclass(frozen=True)
class Config:
    env: EnvConfig = field(default_factory=EnvConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    mode: Literal["default", "hidden", "concat", "crssm"] = opt(
        "crssm", "how the agent sees the context (above)"
    )
    setting: tuple[str, ...] = opt(
        ("dual",), "training setting(s), comma-separated, each with every seed (above)"
    )
    seeds: tuple[int, ...] = opt(
        (0,), "seed labels, comma-separated (alias seed): one agent each"
    )
    expert_part: tuple[int, ...] = opt(
        (),
        "setting=experts: i,n trains part i of n of the expert contexts (in their "
        "order; empty = all)",
        POS,
    )
    devices: int = opt(
        0, "devices the agent axis is split over; 0 = all visible", NONNEG
    )
    run_dir: str = opt(
        "", "run directory; empty = runs/<env>-<obs>-<mode>-<settings>-s<seeds>-<time>"
    )
    resume: str = opt(
        "",
        "continue the run in this directory (steps may grow; progress, "
        "train.checkpoint_every and evaluate may change)",
    )
    progress: bool = opt(True, "progress bar on stderr")
    evaluate: bool = opt(
        False, "after training, evaluate on the 84-context grid (50 episodes)"
    )

    @property
    def total_steps(self) -> int:
        return self.train.steps or ENV_BUDGET[self.env.name]

    @property
    def capacity(self) -> int:
        """Replay rows per agent (over all its envs)."""
        # The last chunk runs whole, so a run writes up to one chunk past its budget.
        return self.train.replay_capacity or steps_written(self)

    @property
    def ratio(self) -> Fraction:
        """Updates per env iteration (all N envs), as a fraction p/q."""
        t = self.train
        r = Fraction(t.train_ratio).limit_denominator(1000)
        return r * self.env.num_envs / (t.batch * t.length)

    @property
    def block(self) -> tuple[int, int]:
        """(env iterations, updates) in one static block of the training scan."""
        r = self.ratio
        return r.denominator, r.numerator

    @property
    def prefill_iters(self) -> int:
        # Enough rows that the replay holds >= prefill windows of length T.
        return self.train.length - 1 + math.ceil(self.train.prefill / self.env.num_envs)


# Training settings: which contexts an agent trains on (dim 0 is gravity; dim 1 is
# CartPole's pole length or Walker's actuator strength).
SETTINGS = {
    "default": "the default context only",
    "single_0": "env.num_contexts contexts, dim 0 sampled in its training range",
    "single_1": "env.num_contexts contexts, dim 1 sampled in its training range",
    "dual": "env.num_contexts contexts, both dims sampled",
    "specific": "one context, given by env.context=<dim0>,<dim1>",
    "experts": "one agent per expert context (20 per seed), each as specific",
}


def is_group(tp) -> bool:
    """Whether a field's type is a config group (a nested dataclass) rather than a leaf."""
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def type_hints(cls) -> dict[str, object]:
    """A config dataclass's field names -> their resolved annotations."""
    return typing.get_type_hints(cls)


def leaf_fields(cls=Config, prefix: str = "") -> dict[str, dataclasses.Field]:
    """Every dotted leaf key of the config tree -> its dataclass field (help, range)."""
    out = {}
    hints = type_hints(cls)
    for f in dataclasses.fields(cls):
        if is_group(hints[f.name]):
            out |= leaf_fields(hints[f.name], prefix + f.name + ".")
        else:
            out[prefix + f.name] = f
    return out


def all_keys(cls=Config, prefix: str = "") -> list[str]:
    """Every dotted key of the config tree, groups too (for --help and suggestions)."""
    keys = []
    for name, tp in type_hints(cls).items():
        full = prefix + name
        keys.append(full)
        if is_group(tp):
            keys += all_keys(tp, full + ".")
    return keys


def iters_per_chunk(cfg: Config) -> int:
    """Env iterations one train chunk runs (a whole number of static blocks)."""
    q, _ = cfg.block
    return max(1, cfg.train.chunk_iters // q) * q


def num_chunks(cfg: Config) -> int:
    """Train chunks needed to reach cfg.total_steps env steps per agent."""
    n = cfg.env.num_envs
    remaining = max(0, cfg.total_steps - cfg.prefill_iters * n)
    return -(-remaining // (iters_per_chunk(cfg) * n))


def steps_written(cfg: Config) -> int:
    """Env steps (replay rows) per agent a whole run writes: prefill + whole chunks."""
    return (
        cfg.prefill_iters + num_chunks(cfg) * iters_per_chunk(cfg)
    ) * cfg.env.num_envs


# Per env, (name, physical lower bound, strict: > rather than >=) of each context dim,
# read from envs/contexts.py (no jax): env.context is checked here, before jax starts.
CONTEXT_BOUNDS = {
    name: tuple(zip(s.names, s.lower, s.strict, strict=True))
    for name, s in env_contexts.SPACES.items()
}


def _get(cfg: Config, key: str):
    for part in key.split("."):
        cfg = getattr(cfg, part)
    return cfg


def _check_context(cfg: Config) -> None:
    """env.context: only with setting=specific, one physical value per context dim."""
    ctx, bounds = cfg.env.context, CONTEXT_BOUNDS[cfg.env.name]
    if "specific" in cfg.setting and not ctx:
        raise ConfigError("setting=specific needs env.context=<dim0>,<dim1>")
    if not ctx:
        return
    if "specific" not in cfg.setting:
        raise ConfigError(
            f"env.context={','.join(map(str, ctx))} is only used by setting=specific, "
            f"not setting={','.join(cfg.setting)}"
        )
    names = ",".join(b[0] for b in bounds)
    if len(ctx) != len(bounds):
        raise ConfigError(
            f"env.context needs {len(bounds)} values ({names}) for {cfg.env.name}, "
            f"got {len(ctx)}"
        )
    for v, (name, lo, strict) in zip(ctx, bounds, strict=True):
        if not math.isfinite(v) or (v <= lo if strict else v < lo):
            op = ">" if strict else ">="
            raise ConfigError(
                f"env.context: non-physical context: {name}={v} (must be {op} {lo})"
            )


def _check_expert_part(cfg: Config) -> None:
    """expert_part=i,n: experts only, 1 <= i <= n <= the env's expert contexts."""
    part = cfg.expert_part
    if not part:
        return
    if "experts" not in cfg.setting:
        raise ConfigError(
            f"expert_part={','.join(map(str, part))} splits setting=experts only, "
            f"not setting={','.join(cfg.setting)}"
        )
    count = len(env_contexts.space(cfg.env.name).unique_experts)
    if len(part) != 2 or not 1 <= part[0] <= part[1] <= count:
        raise ConfigError(
            f"expert_part={','.join(map(str, part))} must be i,n with 1 <= i <= n <= "
            f"{count} ({cfg.env.name}'s expert contexts)"
        )


def validate(cfg: Config) -> Config:
    """Range of every key and cross-field checks; mode=default means the default context only."""
    for s in cfg.setting:
        if s not in SETTINGS:
            extra = did_you_mean(s, SETTINGS)
            raise ConfigError(f"setting={s!r} is not one of {list(SETTINGS)}{extra}")
    if cfg.mode == "default":
        if set(cfg.setting) - {"default", "dual"}:
            raise ConfigError(
                "mode=default trains on the default context only: "
                "use setting=default (or leave it out)"
            )
        cfg = dataclasses.replace(cfg, setting=("default",))
    if cfg.env.solver != "fast" and cfg.env.name != "walker":
        raise ConfigError("env.solver applies to env=walker only")
    for name, values in (("seeds", cfg.seeds), ("setting", cfg.setting)):
        if not values:
            raise ConfigError(f"{name} must name at least one {name.rstrip('s')}")
        dup = sorted({v for v in values if values.count(v) > 1}, key=str)
        if dup:
            raise ConfigError(
                f"{name}={','.join(map(str, values))} repeats {dup[0]}: each agent "
                "must be a distinct (setting, seed)"
            )
    for key, f in leaf_fields().items():
        check(key, _get(cfg, key), f)
    bad = [v for v in cfg.seeds if not 0 <= v <= MAX_SEED]
    if bad:
        raise ConfigError(f"seeds must be in [0, {MAX_SEED}] (uint32), got {bad[0]}")
    if cfg.ratio == 0:
        raise ConfigError(
            f"train.train_ratio={cfg.train.train_ratio} gives no update: with "
            f"B x T = {cfg.train.batch} x {cfg.train.length} and {cfg.env.num_envs} "
            "envs it rounds to 0 updates per 1000 env iterations"
        )
    m = cfg.model
    if m.actor_max_std < m.actor_min_std:
        raise ConfigError(
            f"model.actor_max_std={m.actor_max_std} is below model.actor_min_std={m.actor_min_std}"
        )
    if m.retnorm_lo >= m.retnorm_hi:
        raise ConfigError(
            f"model.retnorm_lo={m.retnorm_lo} must be below model.retnorm_hi={m.retnorm_hi}"
        )
    if m.counterfactual_fraction > 0.0 and cfg.mode != "crssm":
        raise ConfigError(
            f"model.counterfactual_fraction={m.counterfactual_fraction} needs mode=crssm"
        )
    if cfg.env.dynamics == "carl" and cfg.env.name != "cartpole":
        raise ConfigError(
            f"env.dynamics=carl is CartPole's analytic step; {cfg.env.name} has only mjx"
        )
    _check_context(cfg)
    _check_expert_part(cfg)
    if cfg.prefill_iters * cfg.env.num_envs > cfg.capacity:
        raise ConfigError(
            f"the prefill needs {cfg.prefill_iters * cfg.env.num_envs} replay rows per "
            f"agent (train.prefill={cfg.train.prefill} windows of train.length="
            f"{cfg.train.length} over env.num_envs={cfg.env.num_envs} envs), more than "
            f"train.replay_capacity={cfg.capacity} holds"
        )
    return cfg
