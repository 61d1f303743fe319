# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""The shared argument helpers of the ``dcmotor`` commands: one message format, one error."""

import argparse

import pytest

from dcmotor_ros.cli import main
from dcmotor_ros.commands._args import UsageError, finite, number
from dcmotor_ros.core import ga
from dcmotor_ros.core.errors import DcMotorError


@pytest.mark.parametrize('parser,text,message', [
    (number(int, 4), '2', "must be >= 4, got '2'"),
    (number(int, 0), '1.5', "not an integer: '1.5'"),
    (number(float, 0, True), '0', "must be > 0, got '0'"),
    (finite, 'nan', "must be finite, got 'nan'"),
    (finite, 'abc', "not a number: 'abc'"),
])
def test_a_bad_value_names_the_value_and_the_rule(parser, text, message):
    with pytest.raises(argparse.ArgumentTypeError) as info:
        parser(text)
    assert str(info.value) == message


def test_good_values_parse_to_their_type():
    assert number(int, 4)('4') == 4 and isinstance(number(int, 4)('4'), int)
    assert finite('-1.5') == -1.5


@pytest.mark.parametrize('argv,flag,rule', [
    (['tune', '--population', '2'], '--population', "must be >= 4, got '2'"),
    (['hil', '--rigs', '0'], '--rigs', "must be >= 1, got '0'"),
    (['simulate', '--horizon', 'inf'], '--horizon', "must be finite, got 'inf'"),
])
def test_every_command_says_flag_value_and_rule_the_same_way(argv, flag, rule, capsys):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    assert f'argument {flag}: {rule}' in capsys.readouterr().err


def test_usage_error_is_a_dcmotor_error_and_a_value_error():
    assert issubclass(UsageError, DcMotorError) and issubclass(UsageError, ValueError)


@pytest.mark.parametrize('profile,overrides,expected', [
    ('default', {'population': 10, 'max_generations': 5}, 50),
    ('default', {'population': 10, 'max_generations': 5, 'max_evaluations': 20}, 20),
    ('matlab', {'population': 50, 'max_generations': 150}, 50 + 150 * 47),
])
def test_expected_evaluations_of_a_ga_config(profile, overrides, expected):
    assert ga.make_config(profile, **overrides).expected_evaluations == expected
