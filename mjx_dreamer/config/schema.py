"""Frozen config tree, named presets and the ``key=value`` command line (imports no jax)."""

from __future__ import annotations

import dataclasses
import difflib
import json
import math
import types
import typing
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Literal

from envs import contexts as env_contexts

ENV_BUDGET = {"cartpole": 50_000, "walker": 500_000}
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


class ConfigError(ValueError):
    """A bad command-line key or value (printed as one line by the entry scripts)."""


@dataclass(frozen=True)
class EnvConfig:
    name: Literal["cartpole", "walker"] = "cartpole"
    obs: Literal["features", "pixels"] = "features"
    num_envs: int = 4  # parallel envs per agent (authors: 4)
    time_limit_terminal: bool = True  # truncation marked terminal, as the authors ran
    dynamics: Literal["mjx", "carl"] = (
        "mjx"  # cartpole only: carl = CARL's analytic step
    )
    # walker only: fast = 2 Newton / 5 line-search iterations, eulerdamp off (MJX
    # speed tuning); dm_control = 10 / 20 with eulerdamp, dm_control's stepping.
    solver: Literal["fast", "dm_control"] = "fast"
    num_contexts: int = 100  # training contexts sampled per seed
    context: tuple[float, ...] = ()  # the single context of setting=specific


@dataclass(frozen=True)
class ModelConfig:
    deter: int = 512
    hidden: int = 512
    stoch: int = 32
    classes: int = 32
    enc_layers: int = 5  # the authors' vector encoder/decoder kept 5 x 1024
    enc_units: int = 1024
    dec_layers: int = 5
    dec_units: int = 1024
    head_layers: int = 2  # reward, continue, actor, critic
    head_units: int = 512
    cnn_depth: int = 32
    bins: int = 255
    unimix: float = 0.01
    free_bits: float = 1.0
    dyn_scale: float = 0.5
    rep_scale: float = 0.1
    horizon: int = 15
    discount_horizon: float = 333.0
    lam: float = 0.95
    actor_entropy: float = 3e-4
    actor_min_std: float = 0.1
    actor_max_std: float = 1.0
    slow_critic_fraction: float = 0.02
    slow_critic_reg: float = 1.0
    retnorm_decay: float = 0.99
    retnorm_limit: float = 1.0
    retnorm_lo: float = 5.0
    retnorm_hi: float = 95.0
    model_lr: float = 1e-4
    model_eps: float = 1e-8
    model_clip: float = 1000.0
    actor_lr: float = 3e-5
    actor_eps: float = 1e-5
    actor_clip: float = 100.0
    critic_lr: float = 3e-5
    critic_eps: float = 1e-5
    critic_clip: float = 100.0
    compute_dtype: Literal["float32", "bfloat16"] = "float32"
    # Steps per iteration of the observe / imagine scans: fewer, longer loop bodies
    # cut per-iteration launch and sync costs on a GPU; same math, longer compile.
    scan_unroll: int = 1
    # The one-hot latent's share of a first layer as row gathers, not a matmul (same
    # math; faster on a CPU): auto = on a CPU in float32.
    onehot_gather: Literal["auto", "on", "off"] = "auto"
    # The observe scan's weight gradients as one product each after the scan, not
    # accumulated step by step in the backward loop (same math, faster; mjx_dreamer/
    # scan_taps). Off by default: with it, an agent trained in a batch drifts from the
    # same agent trained alone beyond rounding level (docs/benchmarks.md, section 9.4).
    observe_taps: Literal["on", "off"] = "off"
    counterfactual_fraction: float = (
        0.0  # crssm: imagination starts in sampled contexts
    )

    @property
    def discount(self) -> float:
        return 1.0 - 1.0 / self.discount_horizon


@dataclass(frozen=True)
class TrainConfig:
    steps: int = 0  # env steps per agent; 0 = the paper's budget for the env
    batch: int = 16
    length: int = 64
    train_ratio: float = 512.0  # replayed steps per env step (DreamerV3)
    replay_capacity: int = (
        0  # rows per agent; 0 = all the run writes (never evicts, as 1e6 FIFO)
    )
    prefill: int = 1024  # windows in replay before learning starts
    chunk_iters: int = 250  # env iterations per jitted chunk
    checkpoint_every: int = 4  # chunks between checkpoints
    deterministic_eval: bool = False


@dataclass(frozen=True)
class Config:
    env: EnvConfig = field(default_factory=EnvConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    mode: Literal["default", "hidden", "concat", "crssm"] = "crssm"
    setting: tuple[str, ...] = ("dual",)  # several = agents batched in one program
    seeds: tuple[int, ...] = (0,)
    devices: int = 0  # devices the agent axis is split over; 0 = all visible
    run_dir: str = ""
    resume: str = ""
    progress: bool = True
    evaluate: bool = (
        False  # evaluate on the 84-context grid (50 episodes) after training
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


# Presets are overlays: each names only the fields it changes from its group's defaults
# (the dataclass defaults above) and is applied before any key=value override.
_TINY = dict(  # the small networks shared by the debug and cpu presets
    deter=64,
    hidden=64,
    stoch=8,
    classes=8,
    enc_layers=2,
    enc_units=64,
    dec_layers=2,
    dec_units=64,
    head_units=64,
    cnn_depth=8,
)
PRESETS: dict[str, dict[str, dict[str, object]]] = {
    "env": {
        "cartpole": dict(name="cartpole"),
        "walker": dict(name="walker"),
    },
    "model": {
        "small": {},  # the authors' DreamerV3 "small": the defaults
        # Every code path at tiny sizes: seconds on a CPU (tests).
        "debug": _TINY | dict(head_layers=1, horizon=5),
        # CPU-sized but learning: the README's first command (minutes on 2 cores).
        "cpu": _TINY
        | dict(
            # ~3k updates instead of the paper's 25k: larger steps so it learns in minutes.
            model_lr=3e-4,
            actor_lr=1e-4,
            # At 1e-4 the critic's value climbed ~10 per 1k env steps and the return
            # stalled at 200-300; 3e-4 reached >= 475 in 10 min for 3 of 5 seeds
            # (bench/results/learn-cartpole-10min-*-cpu-2026-12-15.json).
            critic_lr=3e-4,
            # 63 twohot bins, not 255: the 255-wide reward/critic outputs over every
            # imagined step were half of the update on a CPU; 63 bins doubled updates/s
            # and learned faster per wall second (bench/results/learn-cartpole-*).
            bins=63,
        ),
        # The zero-shot study on one GPU (docs/study.md): the small config's algorithm
        # and constants at half its widths and a quarter of its latent size, so a
        # program of 30-40 such agents costs about what one small agent costs there.
        # Learning rates as model=cpu: it gets 12.5k updates, half the small config's.
        "study": dict(
            deter=256,
            hidden=256,
            stoch=16,
            classes=16,
            enc_layers=3,
            enc_units=256,
            dec_layers=3,
            dec_units=256,
            head_layers=2,
            head_units=256,
            cnn_depth=16,
            model_lr=3e-4,
            actor_lr=1e-4,
            critic_lr=3e-4,
        ),
    },
    "train": {
        "paper": {},  # the authors' batch, length, train ratio and budget
        "debug": dict(
            batch=4,
            length=16,
            train_ratio=64.0,
            replay_capacity=10_000,
            prefill=64,
            chunk_iters=50,
            steps=2_000,
        ),
        "cpu": dict(
            batch=8,
            length=32,
            train_ratio=128.0,  # measured best of 32 / 64 / 128 per wall second
            prefill=256,
            chunk_iters=250,
            steps=12_000,
        ),
        # B x T as the paper; train ratio 256 (12.5k updates in CartPole's 50k steps).
        "study": dict(train_ratio=256.0),
    },
}
# model=<name> also applies train=<MODEL_TRAIN[name]> unless train= is given: each
# model preset trains with the batch, ratio and budget it was tuned for.
MODEL_TRAIN = {"small": "paper", "debug": "debug", "cpu": "cpu", "study": "study"}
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
# Short top-level spellings for common nested keys.
ALIASES = {"obs": "env.obs", "steps": "train.steps", "seed": "seeds"}


def did_you_mean(word: str, choices, cutoff: float = 0.6) -> str:
    """'; did you mean 'x'?' for the closest of choices, or '' when none is close."""
    hint = difflib.get_close_matches(word, list(choices), n=1, cutoff=cutoff)
    return f"; did you mean {hint[0]!r}?" if hint else ""


def _is_dc(tp) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def _hints(cls) -> dict[str, object]:
    return typing.get_type_hints(cls)


def coerce(key: str, raw: str, tp):
    """Convert a CLI string to the annotated type (ints with _, bools, tuples, Literals)."""
    origin = typing.get_origin(tp)
    if origin is Literal:
        choices = typing.get_args(tp)
        if raw not in choices:
            extra = did_you_mean(raw, choices)
            raise ConfigError(f"{key}={raw!r} is not one of {list(choices)}{extra}")
        return raw
    if origin is tuple:
        (elem, *_rest) = typing.get_args(tp)
        parts = [p for p in raw.split(",") if p.strip()]
        return tuple(coerce(key, p.strip(), elem) for p in parts)
    if tp is bool:
        if raw.lower() in ("1", "true", "yes", "on"):
            return True
        if raw.lower() in ("0", "false", "no", "off"):
            return False
        raise ConfigError(f"{key}={raw!r} is not a bool (true/false)")
    try:
        if tp is int:
            return int(raw.replace("_", ""))
        if tp is float:
            return float(raw.replace("_", ""))
    except ValueError:
        raise ConfigError(f"{key}={raw!r} is not a valid {tp.__name__}") from None
    if tp is str:
        return raw
    if origin in (types.UnionType, typing.Union):
        return raw
    raise ConfigError(f"cannot parse {key}={raw!r}")


def all_keys(cls=Config, prefix: str = "") -> list[str]:
    """Every dotted leaf key of the config tree (for --help and suggestions)."""
    keys = []
    for name, tp in _hints(cls).items():
        full = prefix + name
        if _is_dc(tp):
            keys.append(full)
            keys += all_keys(tp, full + ".")
        else:
            keys.append(full)
    return keys


def _unknown(key: str) -> ConfigError:
    extra = did_you_mean(key, all_keys() + list(ALIASES), cutoff=0.5)
    return ConfigError(f"unknown config key {key!r}{extra} (see --help)")


def _set_leaf(cfg, path: list[str], raw: str, full: str):
    hints = _hints(type(cfg))
    if path[0] not in hints:
        raise _unknown(full)
    tp = hints[path[0]]
    if len(path) == 1:
        if _is_dc(tp):
            raise ConfigError(
                f"{full} selects a preset: {full}=<{'|'.join(PRESETS[full])}>"
            )
        return dataclasses.replace(cfg, **{path[0]: coerce(full, raw, tp)})
    if not _is_dc(tp):
        raise _unknown(full)
    sub = _set_leaf(getattr(cfg, path[0]), path[1:], raw, full)
    return dataclasses.replace(cfg, **{path[0]: sub})


def parse(argv: list[str], base: Config | None = None) -> Config:
    """Parse ``key=value`` arguments into a Config; presets apply before leaf overrides."""
    cfg = base or Config()
    pairs = []
    for arg in argv:
        if "=" not in arg:
            raise ConfigError(
                f"argument {arg!r} is not of the form key=value (see --help)"
            )
        key, raw = arg.split("=", 1)
        pairs.append((ALIASES.get(key, key), raw))
    presets = {k: v for k, v in pairs if k in PRESETS}
    if (
        "model" in presets
        and "train" not in presets
        and presets["model"] in MODEL_TRAIN
    ):
        presets["train"] = MODEL_TRAIN[presets["model"]]
    for group, name in presets.items():
        if name not in PRESETS[group]:
            raise ConfigError(
                f"{group}={name!r} is not a preset; choose from {list(PRESETS[group])}"
            )
        defaults = type(getattr(Config(), group))()
        overlay = dataclasses.replace(defaults, **PRESETS[group][name])
        cfg = dataclasses.replace(cfg, **{group: overlay})
    for key, raw in pairs:
        if key not in PRESETS:
            cfg = _set_leaf(cfg, key.split("."), raw, key)
    return validate(cfg)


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

_POS, _NONNEG = (lambda v: v > 0, "> 0"), (lambda v: v >= 0, ">= 0")
_UNIT = (lambda v: 0 <= v <= 1, "in [0, 1]")
_UNIT_OPEN = (lambda v: 0 <= v < 1, "in [0, 1)")
# Allowed range of every numeric key; units and meanings are in cli.HELP.
RANGES = {
    "devices": _NONNEG,
    "env.num_envs": _POS,
    "env.num_contexts": _POS,
    **{f"model.{k}": _POS for k in ("deter", "hidden", "stoch", "classes")},
    **{f"model.{k}": _POS for k in ("enc_units", "dec_units", "head_units")},
    **{f"model.{k}": _NONNEG for k in ("enc_layers", "dec_layers", "head_layers")},
    "model.cnn_depth": _POS,
    "model.bins": (lambda v: v >= 2, ">= 2"),
    "model.unimix": _UNIT_OPEN,
    "model.free_bits": _NONNEG,
    "model.dyn_scale": _NONNEG,
    "model.rep_scale": _NONNEG,
    "model.horizon": _POS,
    "model.discount_horizon": (lambda v: v >= 1, ">= 1"),
    "model.lam": _UNIT,
    "model.actor_entropy": _NONNEG,
    "model.actor_min_std": _POS,
    "model.actor_max_std": _POS,
    "model.slow_critic_fraction": (lambda v: 0 < v <= 1, "in (0, 1]"),
    "model.slow_critic_reg": _NONNEG,
    "model.retnorm_decay": _UNIT_OPEN,
    "model.retnorm_limit": _POS,
    "model.retnorm_lo": (lambda v: 0 <= v <= 100, "a percentile in [0, 100]"),
    "model.retnorm_hi": (lambda v: 0 <= v <= 100, "a percentile in [0, 100]"),
    **{
        f"model.{n}_{k}": _POS
        for n in ("model", "actor", "critic")
        for k in ("lr", "eps", "clip")
    },
    "model.scan_unroll": _POS,
    "model.counterfactual_fraction": _UNIT,
    "train.steps": (_NONNEG[0], ">= 0 (0 = the paper's budget)"),
    **{f"train.{k}": _POS for k in ("batch", "length", "prefill", "chunk_iters")},
    "train.train_ratio": _POS,
    "train.replay_capacity": (_NONNEG[0], ">= 0 (0 = every row the run writes)"),
    "train.checkpoint_every": _POS,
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
    for key, (ok, need) in RANGES.items():
        v = _get(cfg, key)
        if (isinstance(v, float) and not math.isfinite(v)) or not ok(v):
            raise ConfigError(f"{key} must be {need}, got {v!r}")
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
    if cfg.prefill_iters * cfg.env.num_envs > cfg.capacity:
        raise ConfigError("train.replay_capacity is smaller than the prefill")
    return cfg


def to_dict(cfg: Config) -> dict:
    return dataclasses.asdict(cfg)


def from_dict(d: dict) -> Config:
    """Rebuild a Config from ``to_dict`` output (e.g. a run's config.json)."""

    def build(cls, data):
        kwargs = {}
        for name, tp in _hints(cls).items():
            if name not in data:
                continue
            v = data[name]
            if _is_dc(tp):
                v = build(tp, v)
            elif typing.get_origin(tp) is tuple:
                v = tuple(v)
            kwargs[name] = v
        return cls(**kwargs)

    return build(Config, d)


def dumps(cfg: Config) -> str:
    return json.dumps(to_dict(cfg), indent=2, sort_keys=True)


def help_text() -> str:
    """train.py --help (config_help.help_text)."""
    from mjx_dreamer.config.help import help_text as text

    return text()
