# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""Parameter files: the shipped YAML, clear errors naming key and file, ROS section rules."""

import dataclasses
import math
import pathlib
import re

import pytest
import yaml

from dcmotor_ros.core.config import (ControllerNodeParams, ControllerParams, from_mapping,
                                     PlantParams, read_params_file, replace, SimNodeParams,
                                     split)
from dcmotor_ros.core.errors import ConfigError

CONFIG = pathlib.Path(__file__).resolve().parent.parent / 'config'
SIM_SCHEMAS = (PlantParams, SimNodeParams)
PID_SCHEMAS = (ControllerParams, ControllerNodeParams)


def write(path: pathlib.Path, doc) -> pathlib.Path:
    """Write a YAML document (a mapping, or text as is) and return its path."""
    text = doc if isinstance(doc, str) else yaml.safe_dump(doc, sort_keys=False)
    path.write_text(text, encoding='utf-8')
    return path


def section(params: dict, node: str = 'motor_sim') -> dict:
    """Return a one-node ROS parameter document."""
    return {node: {'ros__parameters': params}}


def names(path: pathlib.Path, key: str) -> str:
    """Return a pattern that needs both the file name and the key in the message."""
    return re.escape(str(path)) + r'.*\b' + re.escape(key) + r'\b'


@pytest.fixture
def params_file(tmp_path):
    """Return a writer of ``params.yaml`` in a fresh directory."""
    return lambda doc: write(tmp_path / 'params.yaml', doc)


# -- the shipped files ------------------------------------------------------------------------

def test_motor_sim_yaml_holds_the_defaults():
    values = read_params_file(CONFIG / 'motor_sim.yaml', 'motor_sim', SIM_SCHEMAS)
    plant, node = split(values, *SIM_SCHEMAS, source='motor_sim.yaml')
    assert plant == PlantParams()
    assert node == SimNodeParams()
    # Every field is in the file (the file documents them all), and nothing else is.
    fields = {f.name for cls in SIM_SCHEMAS for f in dataclasses.fields(cls)}
    assert set(values) == fields
    # The paper's values (Tables 1 and 3).
    assert (plant.armature_resistance, plant.armature_inductance, plant.motor_constant,
            plant.inertia) == (0.0099, 0.73e-3, 1.23, 1.94)
    assert plant.tacho_gain == pytest.approx(0.0273, abs=1e-4)


def test_pid_controller_yaml_holds_the_defaults():
    values = read_params_file(CONFIG / 'pid_controller.yaml', 'pid_controller', PID_SCHEMAS)
    ctrl, node = split(values, *PID_SCHEMAS, source='pid_controller.yaml')
    assert ctrl == ControllerParams()
    assert node == ControllerNodeParams()
    assert ctrl.gains == (9.917, 7.689, 3.804, 2.019)
    fields = {f.name for cls in PID_SCHEMAS for f in dataclasses.fields(cls)}
    assert set(values) == fields


def test_a_node_without_a_section_gets_nothing():
    assert read_params_file(CONFIG / 'motor_sim.yaml', 'pid_controller', PID_SCHEMAS) == {}


def test_values_are_loaded_and_ints_become_floats(params_file):
    path = params_file(section({'inertia': 3, 'viscous_friction': 0.25, 'use_sim_time': True}))
    values = read_params_file(path, 'motor_sim', SIM_SCHEMAS)
    assert values == {'inertia': 3, 'viscous_friction': 0.25, 'use_sim_time': True}
    plant, = split(values, PlantParams, source=str(path))
    assert plant.inertia == 3.0 and isinstance(plant.inertia, float)
    assert plant.viscous_friction == 0.25
    assert plant.armature_resistance == PlantParams().armature_resistance


# -- rejected files: the message names the file and the key ----------------------------------

@pytest.mark.parametrize('key, value', [
    ('inertia', '1.94'),                  # string for a float
    ('inertia', True),                    # bool for a float
    ('armature_resistance', [0.0099]),    # list for a float
    ('noise_seed', 1.5),                  # float for an int
    ('mode', 3),                          # number for a string
])
def test_wrong_type_is_rejected(params_file, key, value):
    path = params_file(section({key: value}))
    with pytest.raises(ConfigError, match=names(path, key)):
        read_params_file(path, 'motor_sim', SIM_SCHEMAS)


@pytest.mark.parametrize('key, value, rule', [
    ('inertia', 0.0, '>= 1e-07 and <= 10000'),
    ('inertia', -1.94, '>= 1e-07'),
    ('inertia', 1e-300, '>= 1e-07'),
    ('armature_resistance', -0.0099, '>= 1e-06'),
    ('armature_inductance', 0.0, '>= 1e-07 and <= 100'),
    ('tacho_time_constant', math.nan, 'finite'),
    ('converter_time_constant', math.inf, 'finite'),
    ('viscous_friction', -0.1, '>= 0'),
    ('rate_hz', 0.0, '>= 1 and <= 1e+06'),
    ('mode', 'fast', "'realtime'"),
])
def test_non_physical_value_is_rejected(params_file, key, value, rule):
    path = params_file(section({'inertia': 2.0, key: value}))
    with pytest.raises(ConfigError, match=names(path, key) + '.*' + re.escape(rule)):
        read_params_file(path, 'motor_sim', SIM_SCHEMAS)


def test_nan_spelled_in_yaml_is_rejected(params_file):
    path = params_file('motor_sim:\n  ros__parameters:\n    inertia: .nan\n')
    with pytest.raises(ConfigError, match=names(path, 'inertia') + '.*nan'):
        read_params_file(path, 'motor_sim', SIM_SCHEMAS)


def test_unknown_key_is_rejected(params_file):
    path = params_file(section({'inertia': 2.0, 'intertia': 2.0}))
    with pytest.raises(ConfigError, match=names(path, 'motor_sim.intertia') + '.*unknown'):
        read_params_file(path, 'motor_sim', SIM_SCHEMAS)


@pytest.mark.parametrize('name', ['clamping', 'Conditional', ''])
def test_bad_antiwindup_name_is_rejected(params_file, name):
    path = params_file(section({'kp': 1.0, 'antiwindup': name}, 'pid_controller'))
    with pytest.raises(ConfigError, match=names(path, 'antiwindup') + ".*'back_calculation'"):
        read_params_file(path, 'pid_controller', PID_SCHEMAS)


def test_tracking_time_shorter_than_the_period_is_rejected():
    with pytest.raises(ConfigError, match=r'\btracking_time\b.*sample period'):
        ControllerParams(tracking_time=1e-4)
    with pytest.raises(ConfigError, match=r'current_tracking_time.*sample period'):
        from_mapping(ControllerParams, {'current_tracking_time': 2e-4, 'rate_hz': 1000.0},
                     'pid.yaml')


@pytest.mark.parametrize('text, message', [
    ('motor_sim: [1, 2\n', 'not valid YAML'),
    ('- motor_sim\n', 'mapping of node names'),
    ('motor_sim:\n  inertia: 2.0\n', "exactly one mapping 'ros__parameters'"),
    ('motor_sim:\n  ros__parameters: 3\n', "exactly one mapping 'ros__parameters'"),
    ('motor_sim:\n  ros__parameters: {}\n  extra: 1\n', "exactly one mapping"),
])
def test_malformed_file_is_rejected(params_file, text, message):
    path = params_file(text)
    with pytest.raises(ConfigError, match=re.escape(str(path)) + '.*' + re.escape(message)):
        read_params_file(path, 'motor_sim', SIM_SCHEMAS)


def test_missing_file_is_rejected(tmp_path):
    path = tmp_path / 'nope.yaml'
    with pytest.raises(ConfigError, match=re.escape(str(path)) + '.*cannot read'):
        read_params_file(path, 'motor_sim')


def test_empty_file_is_no_parameters(params_file):
    assert read_params_file(params_file(''), 'motor_sim', SIM_SCHEMAS) == {}


# -- all or nothing ---------------------------------------------------------------------------

def test_from_mapping_is_all_or_nothing():
    values = {'inertia': 2.5, 'motor_constant': 1.5, 'armature_resistance': -1.0}
    with pytest.raises(ConfigError, match=r'^rig\.yaml: armature_resistance: '):
        from_mapping(PlantParams, values, 'rig.yaml')
    with pytest.raises(ConfigError, match=r'^rig\.yaml: friction: unknown parameter'):
        from_mapping(PlantParams, {'inertia': 2.5, 'friction': 0.1}, 'rig.yaml')


def test_replace_is_all_or_nothing():
    plant = PlantParams(inertia=2.5)
    with pytest.raises(ConfigError, match='armature_resistance'):
        replace(plant, inertia=3.0, armature_resistance=0.0)
    assert plant == PlantParams(inertia=2.5)
    with pytest.raises(dataclasses.FrozenInstanceError):
        plant.inertia = 3.0  # type: ignore[misc]
    assert replace(plant, inertia=3.0).inertia == 3.0


def test_constructor_validates():
    with pytest.raises(ConfigError, match='inertia'):
        PlantParams(inertia=0.0)
    with pytest.raises(ConfigError, match='kp'):
        ControllerParams(kp=-1.0)
    with pytest.raises(ConfigError, match='wd'):
        ControllerParams(wd=0.0)


def test_a_bad_key_anywhere_rejects_the_whole_file(params_file):
    # The bad value comes after good ones and in the wildcard section; nothing is returned.
    path = params_file({'/**': {'ros__parameters': {'rate_hz': 500.0, 'inertia': -2.0}},
                        'motor_sim': {'ros__parameters': {'armature_resistance': 0.02}}})
    with pytest.raises(ConfigError, match=names(path, 'inertia')):
        read_params_file(path, 'motor_sim', SIM_SCHEMAS)


# -- ROS section rules ------------------------------------------------------------------------

@pytest.mark.parametrize('wildcard_first', [True, False])
def test_the_later_of_two_matching_sections_wins(params_file, wildcard_first):
    # rcl applies the matching sections in file order, however specific their names.
    wildcard = {'/**': {'ros__parameters': {'rate_hz': 500.0, 'inertia': 9.0,
                                            'use_sim_time': False}}}
    own = section({'inertia': 2.5}, '/**/motor_sim')
    doc = {**wildcard, **own} if wildcard_first else {**own, **wildcard}
    path = params_file(doc)
    values = read_params_file(path, 'motor_sim', SIM_SCHEMAS, namespace='/rig0')
    inertia = 2.5 if wildcard_first else 9.0
    assert values == {'rate_hz': 500.0, 'inertia': inertia, 'use_sim_time': False}
    plant, = split(values, PlantParams)
    assert (plant.rate_hz, plant.inertia) == (500.0, inertia)


def test_wildcard_alone_applies_to_every_node(params_file):
    path = params_file({'/**': {'ros__parameters': {'rate_hz': 2000.0}}})
    assert read_params_file(path, 'motor_sim', SIM_SCHEMAS) == {'rate_hz': 2000.0}
    assert read_params_file(path, 'pid_controller', PID_SCHEMAS) == {'rate_hz': 2000.0}


@pytest.mark.parametrize('name, applies_in', [
    ('/rig1/motor_sim', ('/rig1',)),
    ('/motor_sim', ('/',)),
    ('motor_sim', ('/',)),
    ('/a/b/motor_sim', ('/a/b',)),
    ('/**/motor_sim', ('/', '/rig1', '/a/b')),
    ('/*', ('/',)),
    ('/rig1/*', ('/rig1',)),
])
def test_a_section_applies_where_rcl_applies_it(params_file, name, applies_in):
    path = params_file({name: {'ros__parameters': {'inertia': 2.5}},
                        '/rig1/pid_controller': {'ros__parameters': {'kp': 3.0}}})
    for ns in ('/', '/rig1', '/a/b'):
        expected = {'inertia': 2.5} if ns in applies_in else {}
        assert read_params_file(path, 'motor_sim', SIM_SCHEMAS, namespace=ns) == expected
    if not name.endswith('*'):  # a '*' node name applies to pid_controller too
        assert read_params_file(path, 'pid_controller', PID_SCHEMAS, namespace='/rig1') == \
            {'kp': 3.0}
        assert read_params_file(path, 'pid_controller', PID_SCHEMAS) == {}


def test_other_nodes_sections_are_not_checked_against_this_node(params_file):
    # pid_controller's keys are unknown to motor_sim, and its bad value is not motor_sim's
    # business; the section of a node whose name merely ends alike does not apply either.
    path = params_file({'/rig1/pid_controller': {'ros__parameters': {'kp': -5.0}},
                        'my_motor_sim': {'ros__parameters': {'inertia': -1.0}},
                        '/rig1/motor_sim': {'ros__parameters': {'inertia': 2.5}}})
    assert read_params_file(path, 'motor_sim', SIM_SCHEMAS, namespace='/rig1') == \
        {'inertia': 2.5}
    with pytest.raises(ConfigError, match=names(path, 'pid_controller.kp')):
        read_params_file(path, 'pid_controller', PID_SCHEMAS, namespace='rig1')


def test_exponent_floats_read_as_ros_reads_them(tmp_path):
    path = tmp_path / 'e.yaml'
    path.write_text('motor_sim:\n  ros__parameters:\n    converter_time_constant: 5e-4\n'
                    '    armature_inductance: 7.3E-4\n')
    values = read_params_file(path, 'motor_sim', (PlantParams,))
    assert values == {'converter_time_constant': 5e-4, 'armature_inductance': 7.3e-4}


def test_each_rig_reads_its_own_section(tmp_path):
    path = tmp_path / 'two.yaml'
    path.write_text('/rig1/motor_sim:\n  ros__parameters: {inertia: 1.0}\n'
                    '/rig2:\n  motor_sim:\n    ros__parameters: {inertia: 2.0}\n')
    assert read_params_file(path, 'motor_sim', namespace='/rig1') == {'inertia': 1.0}
    assert read_params_file(path, 'motor_sim', namespace='/rig2') == {'inertia': 2.0}
    assert read_params_file(path, 'motor_sim') == {}


def test_nested_parameters_are_joined_by_dots(params_file):
    path = params_file({'/**/ga_tuner': {'ros__parameters': {'bounds': {'kp': [0.0, 1.0]},
                                                             'seed': 3}}})
    assert read_params_file(path, 'ga_tuner', namespace='/x') == \
        {'bounds.kp': [0.0, 1.0], 'seed': 3}


@pytest.mark.parametrize('name', ['/**/motor_*', '/1rig/motor_sim', '/rig//motor_sim'])
def test_a_section_name_rcl_refuses_is_refused(params_file, name):
    path = params_file({name: {'ros__parameters': {'inertia': 1.0}}})
    with pytest.raises(ConfigError, match=re.escape(str(path)) + '.*not a valid node name key'):
        read_params_file(path, 'motor_sim')


@pytest.mark.parametrize('node, namespace', [('motor-sim', '/'), ('motor_sim', '/rig 0')])
def test_a_bad_node_or_namespace_is_refused(params_file, node, namespace):
    path = params_file(section({'inertia': 1.0}))
    with pytest.raises(ConfigError, match='not a valid'):
        read_params_file(path, node, namespace=namespace)
