"""train.py --help: the presets, the choices, every key's meaning and range (no jax)."""

from __future__ import annotations

import dataclasses

from mjx_dreamer.config.argv import ALIASES
from mjx_dreamer.config.options import choices_of
from mjx_dreamer.config.presets import MODEL_TRAIN, PRESETS
from mjx_dreamer.config.schema import SETTINGS, Config, type_hints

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
        hints = type_hints(type(obj))
        for f in dataclasses.fields(obj):
            v, key = getattr(obj, f.name), prefix + f.name
            if dataclasses.is_dataclass(v):
                walk(v, key + ".")
                continue
            text = f.metadata["help"]
            choices = choices_of(hints[f.name])
            if choices and key not in ("mode", "env.name", "env.obs"):
                text += f" [{'|'.join(choices)}]"
            rng = f.metadata.get("check")
            if rng and rng.need not in text:
                text += f" [{rng.need}]"
            lines.append(f"  {key:30s} {v!r:12s} {text}")

    walk(Config(), "")
    return "\n".join(lines)
