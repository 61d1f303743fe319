# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Test-session isolation for every ROS 2 test.

The session gets its own ROS_DOMAIN_ID (derived from the process id, so two sessions on one
machine do not meet) and localhost-only discovery, set before any test imports rclpy; node
processes started by tests inherit them.  Tests that need ROS use the ``ros_env`` fixture for
the environment of the processes they start.
"""

import os

import pytest

# Domain ids 0..101 are safe with Fast DDS default ports; keep clear of 0 (the default one).
# DCMOTOR_TEST_DOMAIN_ID pins it, for test sessions run side by side on purpose.
os.environ['ROS_DOMAIN_ID'] = (os.environ.get('DCMOTOR_TEST_DOMAIN_ID')
                               or str(1 + os.getpid() % 100))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.pop('ROS_STATIC_PEERS', None)
os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
os.environ['PYTHONUNBUFFERED'] = '1'


@pytest.fixture(scope='session')
def ros_env():
    """Environment for node processes started by a test: this session's isolated domain."""
    return dict(os.environ)
