# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""The examples in the numerical core's docstrings run and print what they say."""

import doctest
import importlib
import pkgutil

import pytest

import dcmotor_ros.core

MODULES = sorted(m.name for m in pkgutil.iter_modules(dcmotor_ros.core.__path__,
                                                      'dcmotor_ros.core.'))


@pytest.mark.parametrize('name', MODULES)
def test_the_examples_of_a_core_module_hold(name):
    result = doctest.testmod(importlib.import_module(name), report=False,
                             optionflags=doctest.ELLIPSIS)
    assert result.failed == 0, f'{name}: {result.failed} of {result.attempted} examples fail'
