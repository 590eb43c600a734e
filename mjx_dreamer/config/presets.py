"""Named presets: overlays on the config defaults, applied before key=value overrides.

Each preset names only the fields it changes from its group's defaults (the dataclass
defaults of config/schema.py). What the CPU preset's choices were measured against is in
docs/benchmarks.md section 4.1.
"""

from __future__ import annotations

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
        # CPU-sized but learning: the README's first command (minutes on 2 cores). It
        # gets ~3k updates, not the paper's 25k, so its steps are larger; the critic's
        # 3e-4 and the 63 twohot bins (the 255-wide reward and critic outputs over every
        # imagined step are half of a CPU update) are docs/benchmarks.md 4.1's choices.
        "cpu": _TINY | dict(model_lr=3e-4, actor_lr=1e-4, critic_lr=3e-4, bins=63),
        # The zero-shot study on one GPU (docs/study.md): the small config's algorithm
        # and constants at half its widths and a quarter of its latent size, so that a
        # program of tens of agents costs a few times one agent. It gets 12.5k updates,
        # half the small config's: learning rates as model=cpu.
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
            train_ratio=128.0,  # the best of 32 / 64 / 128 per wall second (4.1)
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
