# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
``launch/hil.launch.py`` names only what exists: executables, node names, parameters, remaps.

launch and launch_ros are not installed here, so the launch file is run as a description only:
``generate_launch_description()`` is called with stand-ins for the few launch classes it uses
(:func:`_launch_stand_ins`, put in ``sys.modules`` for the call and removed after).  They only
record their arguments; nothing is launched by them.  What the file names is then checked
against the real thing:

- ``package`` against package.xml, ``executable`` against setup.py's console_scripts, and the
  node ``name`` against the name the executable's node gives itself;
- for each branch of the ``lockstep`` argument, the node is built in this process (its own
  rclpy context, not spun) with the branch's parameter files and values as start-up overrides:
  an unknown parameter or a bad value is refused by the node itself, as at a real start; each
  value named must be the node's value after start-up, and each file's section must be the
  node's;
- each remap's source must be a topic the node publishes or subscribes in one of the modes.

A deliberately wrong copy of the file fails each check (``test_a_wrong_launch_file_fails``).
"""

from __future__ import annotations

import ast
import importlib
import os
import sys
import types
import xml.etree.ElementTree as ElementTree

import pytest
import rclpy
import yaml
from rclpy.node import Node
from rosutil import REPO

from dcmotor_ros.core.config import section_pattern
from dcmotor_ros.core.errors import ConfigError

pytestmark = pytest.mark.ros

LAUNCH = os.path.join(REPO, 'launch', 'hil.launch.py')
NAMESPACE = '/launch_check'


class _Recorded:
    """A launch object stand-in: keeps its positional and keyword arguments."""

    def __init__(self, *args, **kwargs) -> None:
        self.args, self.kwargs = args, kwargs


def _launch_stand_ins() -> dict[str, types.ModuleType]:
    """Modules named as launch's, with one recording class per name the launch file imports."""
    names = {'launch': ['LaunchDescription'], 'launch.actions': ['DeclareLaunchArgument'],
             'launch.conditions': ['IfCondition', 'UnlessCondition'],
             'launch.substitutions': ['LaunchConfiguration', 'PythonExpression'],
             'launch_ros': [], 'launch_ros.actions': ['Node']}
    modules = {}
    for module, classes in names.items():
        modules[module] = types.ModuleType(module)
        for cls in classes:
            setattr(modules[module], cls, type(cls, (_Recorded,), {}))
    share = types.ModuleType('ament_index_python.packages')

    def get_package_share_directory(package: str) -> str:
        assert package == _package_name(), f'share directory of an unknown package {package!r}'
        return REPO  # the installed share/dcmotor_ros has the source tree's config/ (colcon)

    share.get_package_share_directory = get_package_share_directory
    modules['ament_index_python'] = types.ModuleType('ament_index_python')
    modules['ament_index_python.packages'] = share
    return modules


def _describe(path: str, monkeypatch) -> _Recorded:
    """Return the recorded LaunchDescription of the launch file at ``path``."""
    with monkeypatch.context() as patch:
        for name, module in _launch_stand_ins().items():
            patch.setitem(sys.modules, name, module)
        namespace = {'__file__': path, '__name__': 'launch_file'}
        with open(path, encoding='utf-8') as fh:
            exec(compile(fh.read(), path, 'exec'), namespace)
        return namespace['generate_launch_description']()


def _package_name() -> str:
    return ElementTree.parse(os.path.join(REPO, 'package.xml')).getroot().findtext('name')


def _console_scripts() -> dict[str, str]:
    """Return setup.py's console_scripts as {executable: 'module:function'}."""
    with open(os.path.join(REPO, 'setup.py'), encoding='utf-8') as fh:
        tree = ast.parse(fh.read())
    call = next(n for n in ast.walk(tree) if isinstance(n, ast.Call)
                and getattr(n.func, 'id', '') == 'setup')
    entry_points = ast.literal_eval(next(k.value for k in call.keywords
                                         if k.arg == 'entry_points'))
    return dict(tuple(s.strip() for s in line.split('=')) for line in
                entry_points['console_scripts'])


def _node_class(target: str) -> type:
    """Return the Node subclass that the console script ``module:main`` runs."""
    module = importlib.import_module(target.split(':')[0])
    classes = [getattr(module, n) for n in module.__all__
               if isinstance(getattr(module, n), type) and issubclass(getattr(module, n), Node)]
    assert len(classes) == 1, f'{target}: node classes {classes}'
    return classes[0]


def _ros_value(value) -> str:
    return str(value).lower() if isinstance(value, bool) else str(value)


def _built(cls: type, files: list[str], values: dict) -> dict:
    """Build ``cls`` with these start-up parameters; return its name, parameters and topics."""
    # A namespace of its own: a lockstep simulator publishes its tick 0 as it is built.
    args = ['--ros-args', '-r', f'__ns:={NAMESPACE}']
    for path in files:
        args += ['--params-file', path]
    for name, value in values.items():
        args += ['-p', f'{name}:={_ros_value(value)}']
    # The node classes build on the default context: give it these arguments for one build.
    rclpy.init(args=args)
    try:
        node = cls()
        try:
            return {'name': node.get_name(),
                    'parameters': {n: p.value for n, p in
                                   node.get_parameters_by_prefix('').items()},
                    'topics': {e.topic_name for e in (*node.publishers, *node.subscriptions)}}
        finally:
            node.destroy_node()
    except ConfigError as exc:
        raise AssertionError(f'{cls.__name__} refuses the launch file\'s parameters: {exc}')
    finally:
        rclpy.try_shutdown()


def check_launch_file(path: str, monkeypatch) -> None:
    """Fail naming the first thing the launch file at ``path`` names that does not exist."""
    description = _describe(path, monkeypatch)
    entities = description.args[0]
    arguments = {e.args[0]: e.kwargs.get('default_value') for e in entities
                 if type(e).__name__ == 'DeclareLaunchArgument'}
    nodes = [e for e in entities if type(e).__name__ == 'Node']
    assert nodes, 'no Node in the launch description'
    scripts = _console_scripts()
    seen_topics: dict[str, set] = {}
    remaps: list[tuple[str, str]] = []
    for lockstep in ('true', 'false'):
        running = []
        for node in nodes:
            kw = node.kwargs
            condition = kw.get('condition')
            if condition is not None:
                config = condition.args[0]
                assert config.args[0] in arguments, f'undeclared argument {config.args[0]!r}'
                assert config.args[0] == 'lockstep', config.args[0]
                wanted = type(condition).__name__ == 'IfCondition'
                if wanted != (lockstep == 'true'):
                    continue
            running.append(kw['executable'])
            assert kw['package'] == _package_name(), f'package {kw["package"]!r}'
            assert kw['executable'] in scripts, \
                f'executable {kw["executable"]!r} is none of setup.py\'s {sorted(scripts)}'
            cls = _node_class(scripts[kw['executable']])
            files = [p for p in kw.get('parameters', []) if isinstance(p, str)]
            values = {k: v for p in kw.get('parameters', []) if isinstance(p, dict)
                      for k, v in p.items()}
            for p in files:
                assert os.path.isfile(p), f'no parameter file {p}'
            built = _built(cls, files, values)
            assert kw['name'] == built['name'], \
                f'node name {kw["name"]!r}: the executable\'s node is {built["name"]!r}'
            for p in files:
                with open(p, encoding='utf-8') as fh:
                    sections = yaml.safe_load(fh)
                fqn = f'{NAMESPACE}/{built["name"]}'
                for name in sections:  # each section applies to this node, by rcl's rule
                    assert section_pattern(name).fullmatch(fqn), \
                        f'{p}: sections {sorted(sections)}: {name!r} is not for {fqn}'
            for name, value in values.items():
                assert built['parameters'].get(name) == value, \
                    f'{built["name"]}: {name} = {built["parameters"].get(name)!r}, not {value!r}'
            seen_topics.setdefault(built['name'], set()).update(built['topics'])
            remaps += [(built['name'], src if src.startswith('/') else f'{NAMESPACE}/{src}')
                       for src, _ in kw.get('remappings', [])]
        assert sorted(running) == ['motor_sim', 'pid_controller'], \
            f'lockstep:={lockstep} runs {running}'
    for name, source in remaps:
        assert source in seen_topics[name], \
            f'{name}: remap of {source!r}, a topic it never uses ({sorted(seen_topics[name])})'


def test_launch_file_names_what_exists(monkeypatch):
    check_launch_file(LAUNCH, monkeypatch)
    with open(os.path.join(REPO, 'setup.py'), encoding='utf-8') as fh:
        assert "glob('launch/*.launch.py')" in fh.read()  # installed to share/.../launch


@pytest.mark.parametrize('old, new, match', [
    ("{'mode': mode}", "{'mode': mode, 'inertial': 1.0}", 'inertial: unknown parameter'),
    ("{'mode': mode}", "{'mode': 'turbo'}", 'mode.*one of'),
    ("{'use_sim_time': sim_time}", "{'use_sim_time': sim_time, 'gain': 2.0}",
     'gain: unknown parameter'),
    ("executable='pid_controller'", "executable='pid'", "executable 'pid' is none"),
    ("name='motor_sim'", "name='simulator'", "node name 'simulator'"),
    ("package='dcmotor_ros', executable='motor_sim'", "package='dcmotor', executable='motor_sim'",
     "package 'dcmotor'"),
    ("'motor_sim.yaml'", "'pid_controller.yaml'", 'sections'),
    ("remappings=[('/clock', clock)]),\n            Node",
     "remappings=[('/clk', clock)]),\n            Node", "remap of '/clk'"),
    ('IfCondition(lockstep)', 'UnlessCondition(lockstep)', 'runs'),
])
def test_a_wrong_launch_file_fails(tmp_path, monkeypatch, old, new, match):
    with open(LAUNCH, encoding='utf-8') as fh:
        source = fh.read()
    assert source.count(old) == 1, old
    wrong = tmp_path / 'wrong.launch.py'
    wrong.write_text(source.replace(old, new))
    with pytest.raises(AssertionError, match=match):
        check_launch_file(str(wrong), monkeypatch)
