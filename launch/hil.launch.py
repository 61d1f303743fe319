# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Launch the HIL system: N rigs (motor_sim + pid_controller) and, optionally, the ga_tuner.

``ros2 launch dcmotor_ros hil.launch.py [rigs:=N] [namespace:=NS] [lockstep:=true]
[rt_priority:=P] [cpu_affinity:=LIST] [lock_memory:=true] [tuner:=true]
[tuner_params:=FILE]``; without a full ROS install, ``dcmotor bringup`` (one rig)
and ``dcmotor hil`` (rigs and tuner) do the same.

The rigs' namespaces: with ``rigs:=1`` (the default) ``namespace`` itself (default: the root
namespace); with ``rigs:=N`` ``/<namespace>0`` ... ``/<namespace>N-1`` (default prefix
``rig``: ``/rig0``, ``/rig1``, as ``dcmotor hil`` names them).  Each rig's nodes are described
as :func:`dcmotor_ros.hil.supervisor.rig_commands` builds their command lines (the builder of
``dcmotor bringup`` and ``dcmotor hil``): the rig's namespace, its ``/clock`` remapped into it,
the simulator's ``mode`` and the controller's ``use_sim_time`` set from ``lockstep``.  With
``tuner:=true`` the ga_tuner starts with ``tuner_params`` (default: the package's
``config/ga_tuner.yaml``) and ``rigs`` set to the rigs launched.  ``test/test_launch.py``
checks every node, remap and parameter named here against the executables and the builder.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch_ros.actions import Node

PACKAGE = 'dcmotor_ros'


def _true(text):
    return text.strip().lower() in ('true', '1', 'yes')


def rig_namespaces(count, namespace):
    """Return the namespaces of ``count`` rigs (see the module docstring)."""
    name = namespace.strip('/')
    if count == 1:
        return ['/' + name]
    return [f'/{name or "rig"}{i}' for i in range(count)]


def _nodes(context):
    """Describe the nodes, once the launch arguments are known."""
    config = os.path.join(get_package_share_directory(PACKAGE), 'config')
    arg = context.launch_configurations
    count = int(arg['rigs'])
    if count < 1:
        raise ValueError(f'rigs: must be an integer >= 1, got {count}')
    lockstep = _true(arg['lockstep'])
    namespaces = rig_namespaces(count, arg['namespace'])
    # Real-time scheduling of both nodes (docs/nodes.md); the nodes check the values.
    scheduling = {}
    if int(arg['rt_priority']):
        scheduling['realtime_priority'] = int(arg['rt_priority'])
    if arg['cpu_affinity']:
        scheduling['cpu_affinity'] = arg['cpu_affinity']
    if _true(arg['lock_memory']):
        scheduling['lock_memory'] = True
    nodes = []
    for ns in namespaces:
        clock = [('/clock', f'{ns}/clock')] if ns != '/' else []
        nodes += [
            Node(package=PACKAGE, executable='motor_sim', name='motor_sim', namespace=ns,
                 output='screen',
                 parameters=[os.path.join(config, 'motor_sim.yaml'),
                             {'mode': 'lockstep' if lockstep else 'realtime', **scheduling}],
                 remappings=clock),
            Node(package=PACKAGE, executable='pid_controller', name='pid_controller',
                 namespace=ns, output='screen',
                 parameters=[os.path.join(config, 'pid_controller.yaml'),
                             {'use_sim_time': lockstep, **scheduling}],
                 remappings=clock),
        ]
    if _true(arg['tuner']):
        params = arg['tuner_params'] or os.path.join(config, 'ga_tuner.yaml')
        nodes.append(Node(package=PACKAGE, executable='ga_tuner', name='ga_tuner',
                          output='screen', parameters=[params, {'rigs': namespaces}]))
    return nodes


def generate_launch_description():
    """Describe the rigs and the tuner."""
    return LaunchDescription([
        DeclareLaunchArgument('rigs', default_value='1',
                              description='number of rigs (motor_sim + pid_controller pairs)'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of the one rig, or the prefix of the '
                              'rigs (rig: /rig0, /rig1, ...)'),
        DeclareLaunchArgument('lockstep', default_value='false',
                              description='simulators in lockstep, controllers on simulated '
                              'time'),
        DeclareLaunchArgument('rt_priority', default_value='0',
                              description='SCHED_FIFO priority 1-99 of the rig nodes (real '
                              'time only; 0: normal scheduling)'),
        DeclareLaunchArgument('cpu_affinity', default_value='',
                              description="cores of the rig nodes, a CPU list ('1', '0-1'; "
                              "'': any)"),
        DeclareLaunchArgument('lock_memory', default_value='false',
                              description="lock the rig nodes' memory"),
        DeclareLaunchArgument('tuner', default_value='false',
                              description='start the ga_tuner on the rigs'),
        DeclareLaunchArgument('tuner_params', default_value='',
                              description='parameter file of the ga_tuner (default: the '
                              "package's config/ga_tuner.yaml)"),
        OpaqueFunction(function=_nodes),
    ])
