# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Test-session isolation for every ROS 2 test.

The session gets its own ROS_DOMAIN_ID (one no DDS participant on this machine uses, so two
sessions on one machine do not meet) and localhost-only discovery, set before any test module
imports rclpy; node processes started by tests inherit them.  With parallel workers
(pytest-xdist, ``make test``) each worker is a session of its own: the controller hands every
worker a different free domain.  Tests that need ROS use the ``ros_env`` fixture for the
environment of the processes they start.
"""

import os
import random

import pytest

from dcmotor_ros.blas import limit_blas_threads
from dcmotor_ros.hil.processes import free_domain_id


@pytest.hookimpl(optionalhook=True)
def pytest_configure_node(node):
    """
    Give the worker ``node`` a free domain no other worker has.

    The controller holds the reservation (:func:`free_domain_id`) for the whole session, so no
    command a test starts takes a worker's domain before that worker's first participant is up.
    """
    node.workerinput['dcmotor_domain_id'] = free_domain_id()


def pytest_configure(config):
    """
    Isolate the session's ROS traffic before the test modules are imported.

    Domain ids 1..101 are safe with Fast DDS default ports; 0 (the default one) is avoided.
    ``DCMOTOR_TEST_DOMAIN_ID`` pins it, for test sessions run side by side on purpose (an
    xdist worker then takes that id plus its number).
    """
    worker = getattr(config, 'workerinput', None)
    pinned = os.environ.get('DCMOTOR_TEST_DOMAIN_ID')
    if pinned and worker is not None:
        domain = int(pinned) + int(worker['workerid'].lstrip('gw')) + 1
    elif pinned:
        domain = int(pinned)
    elif worker is not None:
        domain = worker['dcmotor_domain_id']
    else:
        domain = free_domain_id()
    os.environ['ROS_DOMAIN_ID'] = str(domain)


os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.pop('ROS_STATIC_PEERS', None)
os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
os.environ['PYTHONUNBUFFERED'] = '1'
# One BLAS thread, as in the package's commands and the tuner node (dcmotor_ros.blas): what a
# test computes and what a process it starts computes agree to the last bit.
limit_blas_threads()


@pytest.fixture(scope='session')
def ros_env():
    """Environment for node processes started by a test: this session's isolated domain."""
    return dict(os.environ)


def pytest_collection_modifyitems(config, items):
    """
    Run the tests in another order when ``DCMOTOR_TEST_ORDER`` says so: the proof they stand alone.

    ``reverse`` reverses the tests of each module, ``shuffle`` or ``shuffle:SEED`` shuffles them
    (seed 0 by default); modules keep their order, so a module's rig is started once.  Unset or
    ``file``: file order.
    """
    order = os.environ.get('DCMOTOR_TEST_ORDER', 'file')
    if order == 'file':
        return
    kind, _, seed = order.partition(':')
    if kind not in ('reverse', 'shuffle'):
        raise pytest.UsageError(f'DCMOTOR_TEST_ORDER: file, reverse or shuffle[:SEED], '
                                f'got {order!r}')
    rng = random.Random(int(seed or 0))
    modules: dict = {}
    for item in items:
        modules.setdefault(item.module.__name__, []).append(item)
    items[:] = []
    for group in modules.values():
        if kind == 'reverse':
            group.reverse()
        else:
            rng.shuffle(group)
        items.extend(group)


def pytest_report_header(config):
    """Say the order of the tests when it is not the file's."""
    order = os.environ.get('DCMOTOR_TEST_ORDER', 'file')
    return None if order == 'file' else f'test order: {order} (DCMOTOR_TEST_ORDER)'
