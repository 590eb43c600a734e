"""train.py --help: the meaning of every config key and of the choices (imports no jax)."""

from __future__ import annotations

import dataclasses
import typing
from typing import Literal

from mjx_dreamer.config.schema import (
    ALIASES,
    MODEL_TRAIN,
    PRESETS,
    RANGES,
    SETTINGS,
    Config,
    _hints,
)

PRESET_HELP = {
    "model": {
        "small": "the authors' DreamerV3 'small' (GRU 512, 32x32 latents); GPU runs",
        "debug": "tiny networks, every code path in seconds on a CPU (tests)",
        "cpu": "small networks, larger learning rates, 63 bins: learns in minutes on a CPU",
        "study": "half the small widths, 16x16 latents: the zero-shot study on a GPU",
    },
    "train": {
        "paper": "B x T = 16 x 64, train ratio 512, the paper's env-step budget",
        "debug": "B x T = 4 x 16, train ratio 64, 2k env steps",
        "cpu": "B x T = 8 x 32, train ratio 128, 12k env steps",
        "study": "B x T = 16 x 64, train ratio 256, the paper's env-step budget",
    },
}
ENVS = {
    "cartpole": "contextual CartPole: gravity, pole length; 2 discrete actions, 500 steps",
    "walker": "contextual planar Walker: gravity, actuator strength; 6 continuous "
    "actions, 1000 steps",
}
OBS = {
    "features": "the state vector",
    "pixels": "64 x 64 x 3 renders of the scene",
}
MODES = {
    "default": "context hidden from the agent; trained on the default context only",
    "hidden": "context hidden from the agent; trained on the sampled contexts",
    "concat": "context appended to the encoder input and reconstructed by the decoder",
    "crssm": "the paper's cRSSM: context fed to the RSSM's GRU input, decoder, reward, "
    "continue, actor and critic",
}
KEY_HELP = {
    "env.name": "environment (env= is the preset that sets it; above)",
    "env.obs": "observations (alias obs; above)",
    "env.num_envs": "parallel envs per agent",
    "env.time_limit_terminal": "the time-limit step counts as terminal (as the authors ran)",
    "env.dynamics": "CartPole only: our MJCF model (mjx) or CARL's analytic step (carl)",
    "env.num_contexts": "training contexts sampled per seed (sampled settings)",
    "env.solver": "Walker only: fast (2 / 5 solver iterations, MJX speed tuning) or "
    "dm_control (10 / 20 with eulerdamp: dm_control's stepping)",
    "env.context": "the context of setting=specific, e.g. 9.8,0.5 (physical units)",
    "model.deter": "GRU (deterministic state) units of the RSSM",
    "model.hidden": "hidden units of the RSSM's input and prior / posterior layers",
    "model.stoch": "stochastic latents of the RSSM",
    "model.classes": "classes per stochastic latent",
    "model.enc_layers": "vector encoder MLP layers",
    "model.enc_units": "vector encoder MLP units",
    "model.dec_layers": "vector decoder MLP layers",
    "model.dec_units": "vector decoder MLP units",
    "model.head_layers": "MLP layers of the reward, continue, actor and critic heads",
    "model.head_units": "MLP units of those heads",
    "model.cnn_depth": "channels of the first image encoder / last decoder layer",
    "model.bins": "twohot bins of the reward and critic heads",
    "model.unimix": "uniform mix into the latent and discrete action distributions",
    "model.free_bits": "KL free bits (nats, on the KL summed over latents)",
    "model.dyn_scale": "loss scale of the dynamics KL (trains the prior)",
    "model.rep_scale": "loss scale of the representation KL (trains the posterior)",
    "model.horizon": "imagination steps per update",
    "model.discount_horizon": "1 / (1 - discount)",
    "model.lam": "lambda of the lambda-returns",
    "model.actor_entropy": "actor entropy bonus",
    "model.actor_min_std": "continuous actions: lowest std",
    "model.actor_max_std": "continuous actions: highest std",
    "model.slow_critic_fraction": "EMA fraction of the slow critic per update",
    "model.slow_critic_reg": "weight of the critic's loss towards the slow critic",
    "model.retnorm_decay": "EMA decay of the return percentiles",
    "model.retnorm_limit": "returns are divided by max(limit, P_hi - P_lo)",
    "model.retnorm_lo": "lower return percentile",
    "model.retnorm_hi": "upper return percentile",
    "model.model_lr": "world model Adam learning rate",
    "model.model_eps": "world model Adam epsilon",
    "model.model_clip": "world model gradient global-norm clip",
    "model.actor_lr": "actor Adam learning rate",
    "model.actor_eps": "actor Adam epsilon",
    "model.actor_clip": "actor gradient global-norm clip",
    "model.critic_lr": "critic Adam learning rate",
    "model.critic_eps": "critic Adam epsilon",
    "model.critic_clip": "critic gradient global-norm clip",
    "model.compute_dtype": "dtype of the network matmuls (parameters stay float32)",
    "model.scan_unroll": "steps per loop iteration of the RSSM scans (same math)",
    "model.onehot_gather": "z W of the one-hot latent as row gathers (auto: CPU, f32)",
    "model.observe_taps": "observe-scan weight gradients once after the scan (faster; off)",
    "model.counterfactual_fraction": "crssm: share of imagination starts in sampled contexts",
    "train.steps": "env steps per agent over all its envs, prefill included; 0 = the "
    "paper's budget (50k CartPole, 500k Walker)",
    "train.batch": "replay windows per update (B)",
    "train.length": "steps per replay window (T)",
    "train.train_ratio": "replayed steps per env step",
    "train.replay_capacity": "replay rows per agent; 0 = every row the run writes",
    "train.prefill": "replay windows of random-policy data before learning",
    "train.chunk_iters": "env iterations per jitted chunk (one log line each)",
    "train.checkpoint_every": "chunks (not env steps) between checkpoints",
    "train.deterministic_eval": "dream.py acts with the actor's mode by default",
    "mode": "how the agent sees the context (above)",
    "setting": "training setting(s), comma-separated, each with every seed (above)",
    "seeds": "seed labels, comma-separated (alias seed): one agent each",
    "devices": "devices the agent axis is split over; 0 = all visible",
    "run_dir": "run directory; empty = runs/<env>-<obs>-<mode>-<settings>-s<seeds>-<time>",
    "resume": "continue the run in this directory (only steps may grow)",
    "progress": "progress bar on stderr",
    "evaluate": "after training, evaluate on the 84-context grid (50 episodes)",
}


def _choices(tp) -> tuple | None:
    return typing.get_args(tp) if typing.get_origin(tp) is Literal else None


def help_text() -> str:
    """--help: presets, the choices of env / obs / mode / setting, every key's meaning."""
    lines = [
        "usage: python train.py [key=value ...]",
        "",
        "presets (overlays on the defaults, applied before the key=value overrides):",
        f"  env={'|'.join(PRESETS['env'])}",
    ]
    for group, names in PRESET_HELP.items():
        for name, text in names.items():
            also = f"; also train={MODEL_TRAIN[name]}" if group == "model" else ""
            lines.append(f"  {group}={name:8s} {text}{also}")
    lines += ["  (model= picks its train= preset unless train= is given)", ""]
    lines += ["env (contexts: gravity and one more dim each):"]
    lines += [f"  {k:9s} {v}" for k, v in ENVS.items()]
    lines += ["obs:"]
    lines += [f"  {k:9s} {v}" for k, v in OBS.items()]
    lines += ["mode (how the agent sees the context):"]
    lines += [f"  {k:9s} {v}" for k, v in MODES.items()]
    lines += ["setting (contexts an agent trains on; dim 0 gravity, dim 1 CartPole's"]
    lines += ["  pole length or Walker's actuator strength):"]
    lines += [f"  {k:9s} {v}" for k, v in SETTINGS.items()]
    lines += ["aliases: " + ", ".join(f"{a} -> {b}" for a, b in ALIASES.items()), ""]
    lines += ["keys (default, meaning):"]

    def walk(obj, prefix):
        hints = _hints(type(obj))
        for f in dataclasses.fields(obj):
            v, key = getattr(obj, f.name), prefix + f.name
            if dataclasses.is_dataclass(v):
                walk(v, key + ".")
                continue
            text = KEY_HELP[key]
            choices = _choices(hints[f.name])
            if choices and key not in ("mode", "env.name", "env.obs"):
                text += f" [{'|'.join(choices)}]"
            rng = RANGES.get(key)
            if rng and rng[1] not in text:
                text += f" [{rng[1]}]"
            lines.append(f"  {key:30s} {v!r:12s} {text}")

    walk(Config(), "")
    return "\n".join(lines)
