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

from dcmotor_ros.core.config import section_pattern
from dcmotor_ros.core.errors import ConfigError
from dcmotor_ros.hil.supervisor import rig_commands

#: The checkout under test (its config/, launch/, setup.py and package.xml).
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

pytestmark = pytest.mark.ros

LAUNCH = os.path.join(REPO, 'launch', 'hil.launch.py')
NAMESPACE = '/launch_check'


class _Recorded:
    """A launch object stand-in: keeps its positional and keyword arguments."""

    def __init__(self, *args, **kwargs) -> None:
        self.args, self.kwargs = args, kwargs


def _launch_stand_ins() -> dict[str, types.ModuleType]:
    """Modules named as launch's, with one recording class per name the launch file imports."""
    names = {'launch': ['LaunchDescription'],
             'launch.actions': ['DeclareLaunchArgument', 'OpaqueFunction'],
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


#: Launch arguments each check runs the file with: one rig and three, both clocks, with and
#: without the tuner, a namespace of the one rig and a prefix of several.
CASES = [
    {'rigs': '1', 'lockstep': 'true', 'tuner': 'false', 'namespace': ''},
    {'rigs': '1', 'lockstep': 'false', 'tuner': 'true', 'namespace': 'bench'},
    {'rigs': '3', 'lockstep': 'true', 'tuner': 'true', 'namespace': ''},
    {'rigs': '2', 'lockstep': 'false', 'tuner': 'false', 'namespace': 'cell'},
]


def _expected_namespaces(case: dict) -> list[str]:
    """Return the rigs' namespaces the docs promise: ``dcmotor hil``'s ``/rig<i>`` by default."""
    count, name = int(case['rigs']), case['namespace']
    return ['/' + name] if count == 1 else [f'/{name or "rig"}{i}' for i in range(count)]


def _from_argv(argv: list[str]) -> dict:
    """Read namespace, remaps and ``-p`` values back from a rig_commands command line."""
    ros = argv[argv.index('--ros-args') + 1:]
    out = {'namespace': None, 'remappings': [], 'values': {}}
    for flag, value in zip(ros[::2], ros[1::2]):
        key, _, val = value.partition(':=')
        if flag == '-r' and key == '__ns':
            out['namespace'] = val
        elif flag == '-r':
            out['remappings'].append((key, val))
        elif flag == '-p':
            out['values'][key] = yaml.safe_load(val)
    return out


class _Context:
    """A launch context stand-in: the launch configurations an OpaqueFunction reads."""

    def __init__(self, configurations: dict) -> None:
        self.launch_configurations = dict(configurations)


def check_launch_file(path: str, monkeypatch) -> None:
    """Fail naming the first thing the launch file at ``path`` names that does not exist."""
    description = _describe(path, monkeypatch)
    entities = description.args[0]
    arguments = {e.args[0]: e.kwargs.get('default_value') for e in entities
                 if type(e).__name__ == 'DeclareLaunchArgument'}
    functions = [e for e in entities if type(e).__name__ == 'OpaqueFunction']
    assert len(functions) == 1, 'one OpaqueFunction describes the nodes'
    scripts = _console_scripts()
    builds: dict = {}
    seen_topics: dict[str, set] = {}
    remaps: list[tuple[str, str]] = []
    for case in CASES:
        assert set(case) <= set(arguments), f'undeclared arguments {set(case) - set(arguments)}'
        nodes = functions[0].kwargs['function'](_Context({**arguments, **case}))
        rigs = _expected_namespaces(case)
        lockstep = case['lockstep'] == 'true'
        for node in nodes:
            kw = node.kwargs
            assert kw['package'] == _package_name(), f'package {kw["package"]!r}'
            assert kw['executable'] in scripts, \
                f'executable {kw["executable"]!r} is none of setup.py\'s {sorted(scripts)}'
            files = [p for p in kw.get('parameters', []) if isinstance(p, str)]
            values = {k: v for p in kw.get('parameters', []) if isinstance(p, dict)
                      for k, v in p.items()}
            for p in files:
                assert os.path.isfile(p), f'no parameter file {p}'
            key = (kw['executable'], tuple(files), repr(sorted(values.items())))
            if key not in builds:
                builds[key] = _built(_node_class(scripts[kw['executable']]), files, values)
            built = builds[key]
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
            # A remap's source: a topic the node uses in one of the modes (checked below).
            seen_topics.setdefault(built['name'], set()).update(built['topics'])
            remaps += [(built['name'], src if src.startswith('/') else f'{NAMESPACE}/{src}')
                       for src, _ in kw.get('remappings', [])]
            if kw['executable'] == 'ga_tuner':
                assert values.get('rigs') == rigs, f'ga_tuner rigs {values.get("rigs")}, ' \
                    f'not the rigs launched {rigs}'
                continue
            # The rig's nodes as the builder of dcmotor bringup and dcmotor hil has them.
            ns = kw.get('namespace')
            assert ns in rigs, f'{case}: namespace {ns!r} is none of {rigs}'
            argv = dict(rig_commands(ns, lockstep))[kw['executable']]
            mirror = _from_argv(argv)
            assert ns == mirror['namespace'], (ns, mirror['namespace'])
            assert list(kw.get('remappings', [])) == mirror['remappings'], \
                f'{built["name"]} in {ns}: remappings {kw.get("remappings")}, rig_commands ' \
                f'has {mirror["remappings"]}'
            assert values == mirror['values'], \
                f'{built["name"]} in {ns}: values {values}, rig_commands has {mirror["values"]}'
        running = sorted(n.kwargs['executable'] for n in nodes)
        want = sorted(['motor_sim', 'pid_controller'] * len(rigs) +
                      (['ga_tuner'] if case['tuner'] == 'true' else []))
        assert running == want, f'{case}: runs {running}, not {want}'
        namespaces = sorted(n.kwargs.get('namespace') for n in nodes
                            if n.kwargs['executable'] == 'motor_sim')
        assert namespaces == sorted(rigs), f'{case}: rigs in {namespaces}, not {rigs}'
    for name, source in remaps:
        assert source in seen_topics[name], \
            f'{name}: remap of {source!r}, a topic it never uses ({sorted(seen_topics[name])})'


def test_launch_file_names_what_exists(monkeypatch):
    check_launch_file(LAUNCH, monkeypatch)
    with open(os.path.join(REPO, 'setup.py'), encoding='utf-8') as fh:
        assert "glob('launch/*.launch.py')" in fh.read()  # installed to share/.../launch


@pytest.mark.parametrize('old, new, match', [
    ("{'mode': 'lockstep' if lockstep else 'realtime', **scheduling}",
     "{'mode': 'lockstep' if lockstep else 'realtime', 'inertial': 1.0}",
     'inertial: unknown parameter'),
    ("{'mode': 'lockstep' if lockstep else 'realtime', **scheduling}", "{'mode': 'turbo'}",
     'mode.*one of'),
    ("{'use_sim_time': lockstep, **scheduling}", "{'use_sim_time': lockstep, 'gain': 2.0}",
     'gain: unknown parameter'),
    ("{'use_sim_time': lockstep, **scheduling}", "{'use_sim_time': True}", 'rig_commands has'),
    ('scheduling = {}', "scheduling = {'realtime_priority': 100}", 'realtime_priority'),
    ("executable='pid_controller'", "executable='pid'", "executable 'pid' is none"),
    ("name='motor_sim'", "name='simulator'", "node name 'simulator'"),
    ("PACKAGE = 'dcmotor_ros'", "PACKAGE = 'dcmotor'", "unknown package 'dcmotor'"),
    ("'motor_sim.yaml'", "'pid_controller.yaml'", 'sections'),
    ("[('/clock', f'{ns}/clock')]", "[('/clk', f'{ns}/clock')]",
     "remap of '/clk'|rig_commands has"),
    ("[('/clock', f'{ns}/clock')]", "[('/clock', '/clock')]", 'rig_commands has'),
    ("{'rigs': namespaces}", "{'rigs': namespaces[:1]}", 'not the rigs launched'),
    ("{'rigs': namespaces}", "{'rigs': namespaces, 'populaton_size': 4}",
     'populaton_size: unknown parameter'),
    ("'ga_tuner.yaml'", "'motor_sim.yaml'", 'unknown parameter|sections'),
    ("executable='ga_tuner'", "executable='tuner'", "executable 'tuner' is none"),
    ('{name or "rig"}{i}', '{name or "rig"}{i + 1}', "namespace '/rig3' is none of"),
    ("if _true(arg['tuner']):", 'if True:', 'runs'),
])
def test_a_wrong_launch_file_fails(tmp_path, monkeypatch, old, new, match):
    with open(LAUNCH, encoding='utf-8') as fh:
        source = fh.read()
    assert source.count(old) == 1, old
    wrong = tmp_path / 'wrong.launch.py'
    wrong.write_text(source.replace(old, new))
    with pytest.raises(AssertionError, match=match):
        check_launch_file(str(wrong), monkeypatch)
