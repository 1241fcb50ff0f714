"""benchmarks/paired_speed.py: its policy variants are parsed or refused by name."""

from __future__ import annotations

import pytest


@pytest.fixture
def paired_speed(benchmark_module):
    return benchmark_module("paired_speed")


def test_variants_parse(paired_speed):
    args = paired_speed.parse_args(
        ["--policies", 'shared={"shared_lstm": true}', 'small={"lstm_hidden_size": 64}', "--lengths"]
    )
    assert args.policies == [("shared", '{"shared_lstm": true}'), ("small", '{"lstm_hidden_size": 64}')]
    assert args.lengths == []  # only sb3-contrib's sequences
    assert args.discriminator_kwargs is None and args.device == "cpu"


@pytest.mark.parametrize(
    "variant, message",
    [
        ('{"shared_lstm": true}', "NAME=JSON"),
        ("packaged={}", "is the packaged policy"),
        ("x={shared_lstm: true}", "not JSON"),
        ("x=[1, 2]", "JSON object expected"),
    ],
)
def test_bad_variants_are_refused(paired_speed, variant, message, capsys):
    with pytest.raises(SystemExit):
        paired_speed.parse_args(["--policies", variant])
    assert message in capsys.readouterr().err


def test_a_name_twice_is_refused(paired_speed, capsys):
    with pytest.raises(SystemExit):
        paired_speed.parse_args(["--policies", "a={}", 'a={"lstm_hidden_size": 8}'])
    assert "appears twice" in capsys.readouterr().err
