# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Launch the HIL loop: motor_sim and pid_controller with the package's config files.

``ros2 launch dcmotor_ros hil.launch.py [namespace:=rig1] [lockstep:=true]``; without a full ROS
install, ``dcmotor bringup [--lockstep] [--ns NS]`` does the same.  The nodes are described as
:func:`dcmotor_ros.hil.supervisor.rig_commands` builds their command lines (the builder of
``dcmotor bringup`` and ``dcmotor hil``): the rig's namespace, its ``/clock`` remapped into it,
the simulator's ``mode`` and the controller's ``use_sim_time`` set from ``lockstep``.  Keep the
two in step.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition, UnlessCondition
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node


def generate_launch_description():
    """Describe the two nodes of one rig."""
    config = os.path.join(get_package_share_directory('dcmotor_ros'), 'config')
    namespace = LaunchConfiguration('namespace')
    lockstep = LaunchConfiguration('lockstep')
    clock = PythonExpression(["'/' + '", namespace, "'.strip('/') + '/clock' if '", namespace,
                              "'.strip('/') else '/clock'"])
    nodes = []
    for condition, mode, sim_time in ((IfCondition(lockstep), 'lockstep', True),
                                      (UnlessCondition(lockstep), 'realtime', False)):
        nodes += [
            Node(package='dcmotor_ros', executable='motor_sim', name='motor_sim',
                 namespace=namespace, condition=condition, output='screen',
                 parameters=[os.path.join(config, 'motor_sim.yaml'), {'mode': mode}],
                 remappings=[('/clock', clock)]),
            Node(package='dcmotor_ros', executable='pid_controller', name='pid_controller',
                 namespace=namespace, condition=condition, output='screen',
                 parameters=[os.path.join(config, 'pid_controller.yaml'),
                             {'use_sim_time': sim_time}],
                 remappings=[('/clock', clock)]),
        ]
    return LaunchDescription([
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of the rig, e.g. rig1'),
        DeclareLaunchArgument('lockstep', default_value='false',
                              description='simulator in lockstep, controller on simulated time'),
        *nodes,
    ])
