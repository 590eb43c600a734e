"""The option framework every script reads its arguments with (config/options.py)."""

import dataclasses
from typing import Literal

import pytest

from mjx_dreamer.config import options
from mjx_dreamer.config.options import POS, ConfigError, between, opt


@dataclasses.dataclass(frozen=True)
class Opts:
    episodes: int = opt(50, "episodes per context", POS)
    rate: float = opt(0.5, "a rate", between(0, 1))
    fast: bool = opt(False, "go fast")
    kind: Literal["a", "b"] = opt("a", "which kind")
    block: str = opt("x-1", "a named thing", choices=("x-1", "y-2"))
    agents: tuple[int, ...] = opt((1, 10), "agent counts")
    drop: int | None = opt(None, "none or an index")


def test_every_spelling_reads_the_same_options():
    want = Opts(episodes=3, fast=True, kind="b", agents=(1, 2))
    for argv in (
        ["episodes=3", "fast=true", "kind=b", "agents=1,2"],
        ["--episodes", "3", "--fast", "--kind=b", "--agents", "1,2"],
        ["--episodes=3", "fast=yes", "--kind", "b", "agents=1,2"],
    ):
        got = options.parse(Opts, argv)
        assert got.options == want, argv
        assert got.given == {"episodes", "fast", "kind", "agents"}
    assert options.parse(Opts, ["--no-fast"]).options.fast is False
    assert options.parse(Opts, ["drop=none"]).options.drop is None
    assert options.parse(Opts, ["drop=8"]).options.drop == 8


def test_positional_words_rest_and_prefix():
    got = options.parse(
        Opts,
        ["runs/a", "episodes=2", "model.deter=8", "runs/b"],
        positional=True,
        rest=True,
    )
    assert got.words == ["runs/a", "runs/b"] and got.rest == ["model.deter=8"]
    assert got.options.episodes == 2
    assert options.parse(Opts, ["ev.episodes=4"], prefix="ev.").options.episodes == 4


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["episdes=3"], "unknown key 'episdes'; did you mean 'episodes'?"),
        (["episodes=0"], "episodes must be > 0, got 0"),
        (["rate=1.5"], "rate must be in [0, 1], got 1.5"),
        (["rate=nan"], "rate='nan' is not a valid float"),
        (["episodes=x"], "episodes='x' is not a valid int"),
        (["kind=c"], "kind='c' is not one of ['a', 'b']"),
        (
            ["block=y-3"],
            "block='y-3' is not one of ['x-1', 'y-2']; did you mean 'y-2'?",
        ),
        (["fast=maybe"], "fast='maybe' is not a bool"),
        (["runs/a"], "is not of the form key=value"),
        (["--episodes"], "--episodes needs a value"),
        (["--bogus"], "unknown option '--bogus'"),
        (["episodes=2", "episodes=3"], "episodes is given twice"),
        ([f"kind={'a' * 5000}"], "a value of 5000 characters is too long"),
    ],
)
def test_bad_arguments_are_one_line_errors(argv, needle):
    with pytest.raises(ConfigError) as e:
        options.parse(Opts, argv)
    assert needle in str(e.value) and "\n" not in str(e.value)
    assert len(str(e.value)) < 200


def test_help_lines_show_defaults_choices_and_ranges():
    lines = options.help_lines(Opts)
    assert len(lines) == len(dataclasses.fields(Opts))
    text = "\n".join(lines)
    assert "episodes=50" in text and "[> 0]" in text
    assert "kind=a" in text and "[a|b]" in text and "[x-1|y-2]" in text
    assert "agents=1,10" in text and "fast=false" in text and "drop=none" in text
