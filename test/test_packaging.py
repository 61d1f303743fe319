# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Every library the package imports is declared: in package.xml (rosdep) and in setup.py (pip).

The imports are read from the sources (``ast``); a ROS package is declared in package.xml by
its name, a Python library by its rosdep key; for pip, each imported module's distribution in
this environment must be one that ``install_requires`` pulls in (directly or through its
requirements).  The launch file is for full ROS installs (the registry has no ``launch``), so
only package.xml must name what it imports.
"""

import ast
import importlib.metadata as md
import pathlib
import re
import sys
import xml.etree.ElementTree as ET

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
#: Python libraries by rosdep key; None: no rosdep key exists (package.xml says so).
ROSDEP = {'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'yaml': 'python3-yaml',
          'numba': 'python3-numba', 'matplotlib': 'python3-matplotlib', 'tqdm': 'python3-tqdm',
          'threadpoolctl': 'python3-threadpoolctl', 'rosbags': None}


def _imports(paths) -> set[str]:
    out = set()
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'))):
            if isinstance(node, ast.Import):
                out |= {a.name.split('.')[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                out.add(node.module.split('.')[0])
    return out - set(sys.stdlib_module_names) - {'__future__', 'dcmotor_ros'}


PACKAGE = _imports(sorted((ROOT / 'dcmotor_ros').rglob('*.py')))
LAUNCH = _imports(sorted((ROOT / 'launch').glob('*.py')))


def _exec_depends() -> set[str]:
    tree = ET.parse(ROOT / 'package.xml')
    return {e.text.strip() for tag in ('exec_depend', 'depend') for e in tree.iter(tag)}


def _install_requires() -> list[str]:
    for node in ast.walk(ast.parse((ROOT / 'setup.py').read_text(encoding='utf-8'))):
        if isinstance(node, ast.Assign) and getattr(node.targets[0], 'id', '') == \
                'install_requires':
            return ast.literal_eval(node.value)
    raise AssertionError('setup.py: no install_requires list')


def _name(requirement: str) -> str:
    return re.split(r'[\s<>=!~;\[]', requirement, maxsplit=1)[0].lower().replace('_', '-')


def _closure(names) -> set[str]:
    """Distributions that installing ``names`` installs (as this environment resolves them)."""
    todo, seen = [_name(n) for n in names], set()
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        try:
            reqs = md.requires(name) or []
        except md.PackageNotFoundError:
            continue
        todo += [_name(r) for r in reqs if 'extra ==' not in r]
    return seen


def test_the_sources_import_what_this_test_knows():
    assert {'rclpy', 'numpy', 'rosbags'} <= PACKAGE
    assert {'launch', 'launch_ros', 'ament_index_python'} <= LAUNCH


@pytest.mark.parametrize('module', sorted(PACKAGE | LAUNCH))
def test_package_xml_names_every_import(module):
    deps = _exec_depends()
    if module in ROSDEP:
        key = ROSDEP[module]
        if key is None:
            assert module in (ROOT / 'package.xml').read_text(encoding='utf-8'), \
                f'{module}: no rosdep key; package.xml must say so'
        else:
            assert key in deps, f'{module}: package.xml lacks <exec_depend>{key}'
    else:
        assert module in deps, f'{module}: package.xml lacks <exec_depend>{module}'


@pytest.mark.parametrize('module', sorted(PACKAGE))
def test_setup_py_installs_every_import(module):
    dists = md.packages_distributions().get(module)
    assert dists, f'{module}: not installed in this environment'
    installed = _closure(_install_requires())
    assert {_name(d) for d in dists} & installed, \
        f'{module} (from {dists}) is not pulled in by install_requires'
