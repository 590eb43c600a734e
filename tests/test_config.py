"""Config parsing: presets before leaves, suggestions, coercion, round trip."""

import pytest

from mjx_dreamer import config as C


def test_defaults_are_the_paper_config():
    cfg = C.parse([])
    assert (
        cfg.model.deter == 512
        and cfg.model.enc_units == 1024
        and cfg.model.enc_layers == 5
    )
    assert (cfg.train.batch, cfg.train.length, cfg.train.train_ratio) == (16, 64, 512.0)
    # 512 replayed steps per env step with B*T = 1024 and 4 envs -> 2 updates/iteration.
    assert cfg.block == (1, 2)
    assert cfg.total_steps == 50_000
    assert C.parse(["env=walker"]).total_steps == 500_000


@pytest.mark.parametrize(
    "argv", [["env=cartpole"], ["env=walker"], ["model=debug", "steps=1234"]]
)
def test_default_replay_never_evicts_and_budget_overshoot_is_under_a_chunk(argv):
    cfg = C.parse(argv)
    n = cfg.env.num_envs
    chunk = C.iters_per_chunk(cfg) * n
    written = cfg.prefill_iters * n + C.num_chunks(cfg) * chunk  # rows the run adds
    assert -(-cfg.capacity // n) * n >= written  # the per-env rings hold every row
    assert 0 <= written - cfg.total_steps < chunk


def test_preset_applies_before_leaf_regardless_of_order():
    a = C.parse(["model.deter=32", "model=debug"])
    b = C.parse(["model=debug", "model.deter=32"])
    assert a == b and a.model.deter == 32 and a.model.stoch == 8
    # model=debug picks the debug train preset unless train= is given.
    assert a.train.batch == 4
    assert C.parse(["model=debug", "train=paper"]).train.batch == 16


def test_coercion_and_aliases():
    cfg = C.parse(
        [
            "seeds=0,42,1337",
            "steps=10_000",
            "obs=pixels",
            "env.time_limit_terminal=false",
            "setting=single_0,dual",
        ]
    )
    assert cfg.seeds == (0, 42, 1337) and cfg.train.steps == 10_000
    assert cfg.env.obs == "pixels" and cfg.env.time_limit_terminal is False
    assert cfg.setting == ("single_0", "dual")


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["modle=crssm"], "did you mean 'mode'"),
        (["train.batchsize=3"], "did you mean 'train.batch'"),
        (["mode=crsm"], "did you mean 'crssm'"),
        (["setting=dul"], "did you mean 'dual'"),
        (["env=walkr"], "not a preset"),
        (["train.batch=abc"], "not a valid int"),
        (["train.batch=0"], "must be positive"),
        (["mode"], "key=value"),
        (["setting=specific"], "env.context"),
        (["mode=default", "setting=single_0"], "default context only"),
        (["env=cartpole", "env.solver=dm_control"], "env=walker only"),
        (["env.solver=exact"], "not one of"),
    ],
)
def test_bad_input_has_a_clear_error(argv, needle):
    with pytest.raises(C.ConfigError, match=needle.replace("(", r"\(")):
        C.parse(argv)


def test_round_trip_and_ratio_blocks():
    cfg = C.parse(
        [
            "env=walker",
            "mode=concat",
            "model=debug",
            "env.num_envs=3",
            "env.context=9.81,1.5",
            "setting=specific",
        ]
    )
    assert C.from_dict(C.to_dict(cfg)) == cfg
    # 64 replayed steps per env step, B*T = 64, 3 envs -> 3 updates per iteration.
    assert cfg.block == (1, 3)
    odd = C.parse(["model=debug", "train.train_ratio=16", "env.num_envs=2"])
    assert odd.block == (2, 1)  # 1 update every 2 iterations


def test_help_lists_every_key():
    text = C.help_text()
    for key in ("env.obs", "model.deter", "train.train_ratio", "mode", "seeds"):
        assert key in text


def test_study_preset_keeps_the_algorithm_and_shrinks_sizes():
    """model=study: the small config's constants, smaller nets, train ratio 256."""
    small, study = C.parse([]), C.parse(["model=study"])
    assert study.train.train_ratio == 256 and study.ratio == 1  # one update per iter
    assert (study.train.batch, study.train.length) == (16, 64)
    assert study.model.deter < small.model.deter and study.model.bins == 255
    for k in ("free_bits", "horizon", "discount_horizon", "lam", "unimix"):
        assert getattr(study.model, k) == getattr(small.model, k), k
