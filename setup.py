# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""ament_python package setup: `colcon build` and `pip install` both use it."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'dcmotor_ros'

# What `pip install .` needs for a working `dcmotor` and the node executables on a machine
# without a ROS install: the ROS 2 Jazzy client library, messages and middleware as wheels from
# the package registry, and the Python libraries (requirements.txt pins the tested versions).
# colcon does not install these: on a ROS install, package.xml and rosdep provide them.
# rosbags is held to 0.11: hil/bag.py extends its mcap writer (the channel metadata).
install_requires = [
    'setuptools',
    'ros-jazzy-rclpy>=7.1',
    'ros-jazzy-common-interfaces>=5.3',
    'ros-jazzy-rmw-fastrtps-cpp>=8.4',
    'numpy>=2.0',
    'scipy>=1.13',
    'threadpoolctl>=3.1',
    'numba>=0.60',
    'PyYAML>=6.0',
    'rosbags>=0.11.9,<0.12',
    'matplotlib>=3.8',
    'tqdm>=4.60',
]

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'bench']),
    package_data={'dcmotor_ros.ros': ['fastdds_profiles.xml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/config/rigs', glob('config/rigs/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ],
    install_requires=install_requires,
    zip_safe=True,
    maintainer='dcmotor_ros developers',
    maintainer_email='dev@dcmotor-ros.invalid',
    description='Simulated HIL velocity control of a DC motor with GA-tuned cascade PID.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'dcmotor = dcmotor_ros.cli:main',
            'motor_sim = dcmotor_ros.motor_sim_node:main',
            'pid_controller = dcmotor_ros.pid_controller_node:main',
            'ga_tuner = dcmotor_ros.ga_tuner_node:main',
        ],
    },
)
