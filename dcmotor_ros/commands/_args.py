# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The argument helpers every ``dcmotor`` subcommand shares.

:class:`UsageError` is the error of a bad flag or value (``dcmotor`` prints it on one line and
exits with code 2); :func:`number` builds the argparse ``type=`` of a numeric flag.  Every
message names the flag (argparse prefixes ``argument --flag:``), the value given and the rule
it breaks, e.g. ``argument --population: must be >= 4, got '2'``.

This module starts with ``_``: it is not a subcommand (see ``cli.build_parser``).
"""

from __future__ import annotations

import argparse
import math
from typing import Callable

from dcmotor_ros.core.errors import DcMotorError

__all__ = ['UsageError', 'number', 'finite']


class UsageError(DcMotorError, ValueError):
    """A flag or value given on the command line is invalid (exit code 2)."""


def number(kind: Callable = float, low: float | None = None,
           strict: bool = False) -> Callable[[str], float]:
    """
    Return an argparse ``type=`` that parses a finite ``kind`` (int or float) with a lower bound.

    Parameters
    ----------
    kind
        ``int`` or ``float``.
    low
        The lower bound, or None for any finite value.
    strict
        True: the value must be > ``low``; False: >= ``low``.

    Returns
    -------
    Callable[[str], float]
        The parser; it raises :class:`argparse.ArgumentTypeError` naming the value and the rule.

    Examples
    --------
    >>> number(int, 4)('10')
    10

    """
    what = 'an integer' if kind is int else 'a number'
    rule = 'finite' if low is None else f'{">" if strict else ">="} {low:g}'

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'not {what}: {text!r}') from None
        if not math.isfinite(value) or (low is not None and (value <= low if strict
                                                             else value < low)):
            raise argparse.ArgumentTypeError(f'must be {rule}, got {text!r}')
        return value
    parse.__name__ = kind.__name__  # argparse names the type in its own messages
    return parse


#: Any finite float.
finite = number(float)
