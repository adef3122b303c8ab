"""Option values with or without their unit (torsion/cli/values.py): the same number either way,
converted by pint's factors (an independent check: 1 rpm = 2 pi / 60 rad/s), and the mistakes a
new user makes refused by argparse, naming the option."""

from __future__ import annotations

import argparse
import math

import pytest

from torsion.cli.values import quantity, throttle


def test_a_plain_number_is_in_the_options_unit():
    assert quantity("rpm")("1200") == 1200.0
    assert quantity("s")("0.3") == 0.3


@pytest.mark.parametrize(
    ("unit", "text", "expected"),
    [
        ("rpm", "1200 rpm", 1200.0),
        ("rpm", "125.66370614359172 rad/s", 1200.0),  # 1200 x 2 pi / 60
        ("s", "300ms", 0.3),
        ("s", "2 min", 120.0),
        ("Hz", "5.12 kHz", 5120.0),
        ("N*m", "2 kN*m", 2000.0),
        ("N*m", "2000 Nm", 2000.0),
        ("deg", "0.1 rad", math.degrees(0.1)),
    ],
)
def test_a_value_with_a_unit_is_converted(unit, text, expected):
    assert quantity(unit)(text) == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize(
    ("make", "text", "words"),
    [
        (quantity("rpm"), "20 s", "not a value in rpm"),
        (quantity("rpm"), "fast", "not a value in rpm"),
        (quantity("s", positive=True), "0", "above 0 s"),
        (quantity("s", non_negative=True), "-1 s", "0 s or more"),
        (quantity("Hz"), "inf", "finite"),
    ],
)
def test_wrong_values_are_refused(make, text, words):
    with pytest.raises(argparse.ArgumentTypeError, match=words):
        make(text)


@pytest.mark.parametrize(
    ("text", "expected"), [("wot", 1.0), ("WOT", 1.0), ("pot", 0.5), ("0.7", 0.7), ("70 %", 0.7)]
)
def test_throttle_words_numbers_and_percentages(text, expected):
    assert throttle(text) == pytest.approx(expected)


@pytest.mark.parametrize("text", ["1.5", "-0.1", "full", "120 %"])
def test_throttle_outside_0_1_is_refused(text):
    with pytest.raises(argparse.ArgumentTypeError, match="wot, pot"):
        throttle(text)


def test_the_commands_take_units_and_refuse_a_wrong_one(capsys):
    from torsion.cli.main import build_parser

    parser = build_parser()
    args = parser.parse_args(["modes", "--rpm", "1200 rpm", "--throttle", "wot"])
    assert (args.rpm, args.throttle) == (1200.0, 1.0)
    sim = ["simulate", "--out", "run.csv"]
    args = parser.parse_args([*sim, "--end-time", "300ms", "--throttle", "pot"])
    assert (args.end_time, args.throttle) == (pytest.approx(0.3), 0.5)
    assert parser.parse_args(sim).throttle == 1.0  # the default, wot
    assert parser.parse_args(["campbell", "--throttle", "pot"]).throttle == 0.5
    with pytest.raises(SystemExit) as exit_:
        parser.parse_args(["response", "--rpm-step", "5 s"])
    assert exit_.value.code == 2
    assert "argument --rpm-step" in capsys.readouterr().err
