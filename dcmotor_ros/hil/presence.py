# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Whether a rig is there and is what it claims to be, before the runner drives it.

A rig is ready when its nodes, their services and topics are in the graph, the simulator has
said its status and the loop ticks.  The simulator must publish the rig's ``motor/velocity``
(:class:`~dcmotor_ros.hil.errors.NotASimulator` otherwise) and the controller declare ``kp``,
``ki``, ``kd`` and ``wd`` as doubles (:class:`~dcmotor_ros.hil.errors.NotAController`): the
tuner never writes gains into an unrelated node.  The checks read the graph and the
controller's parameters only; the simulator's parameters are read in ``hybrid`` mode alone.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Callable

from rcl_interfaces.msg import ParameterType
from rclpy.node import NodeNameNonExistentError

from dcmotor_ros.core import config as cfg
from dcmotor_ros.core.controller import GAIN_NAMES
from dcmotor_ros.ros import diagnostics

from .errors import Interrupted, NotAController, NotASimulator, RigFault, RigMissing
from .link import HEARTBEAT_PERIOD, NOTICE, RigLink
from .settings import rig_topic
from .simstatus import SimulatorStatus

__all__ = ['missing', 'wait_ready', 'verify', 'ensure_alone', 'read_config', 'ensure_ticking',
           'SIM_GRACE']

#: Seconds a simulator node may be seen without its ``motor/velocity`` publisher before it is
#: refused as not a motor_sim (the graph learns a new node's endpoints one by one).
SIM_GRACE = 2 * HEARTBEAT_PERIOD


def missing(link: RigLink, status: SimulatorStatus, read_plant: bool) -> list[str]:
    """Name what of the rig is not visible yet (nodes, services, topics, the status)."""
    names = {(ns.rstrip('/') + '/' + n) for n, ns in link.node.get_node_names_and_namespaces()}
    out = [n for n in (link.simulator, link.controller) if n not in names]
    if not link.params.reset_ready() and link.controller not in out:
        out.append(f'{link.controller}/reset')
    if not link.params.parameter_services_ready() and link.controller not in out:
        out.append(f'{link.controller} parameter services')
    if read_plant and not link.sim.parameter_services_ready() and link.simulator not in out:
        out.append(f'{link.simulator} parameter services')
    if not out:
        out += link.recorder.ensure_subscriptions()
    if not out and not link.recorder.matched():
        out.append(f'{rig_topic(link.rig, "motor/*")} publishers')
    if not out and 'level' not in status.latest():
        out.append(f'{link.simulator} status on {diagnostics.TOPIC}')
    return out


def wait_ready(link: RigLink, what_is_missing: Callable[[], list[str]],
               check: Callable[[float | None], None], stop: threading.Event) -> None:
    """
    Wait until nothing of the rig is missing and ``check(fresh)`` passes.

    ``fresh``: after a death, the monotonic time after which the loop must tick (the ticks of
    the processes that died prove nothing), else None.  A RigFault of ``check`` (a node seen but
    gone: killed, not yet forgotten by the graph) is waited out like something missing.

    Raises
    ------
    RigMissing
        After ``wait_timeout`` s, naming what is missing.
    Interrupted
        When ``stop`` is set.

    """
    t0 = time.monotonic()
    fresh = t0 if link.dead is not None else None
    # A death seen before now is the past of the processes waited for: those that answer.
    link.clear_faults()
    said = -math.inf
    while True:
        absent = what_is_missing()
        if not absent:
            try:
                check(fresh)
                break
            except RigFault as exc:
                absent = [str(exc)]
                link.clear_faults()  # known now: wait for the processes that answer
        waited = time.monotonic() - t0
        if waited >= link.wait_timeout:
            raise RigMissing(f'rig {link.rig}: gave up after {link.wait_timeout:g} s waiting '
                             f'for {", ".join(absent)}', absent)
        if waited - said >= NOTICE:
            link.log(f'rig {link.rig}: waiting for {", ".join(absent)} '
                     f'({waited:.0f} s of {link.wait_timeout:g} s)')
            said = waited
        if stop.wait(0.1):
            raise Interrupted('stopped')
    # A death during the wait stays known: the next evaluation fails at once, naming it.
    link.healthy = link.dead is None


def verify(link: RigLink, stop: threading.Event) -> None:
    """
    Check that the simulator is a motor_sim and the controller a pid_controller.

    The simulator must publish the rig's ``motor/velocity`` (its graph, not its parameters);
    the controller must declare kp, ki, kd, wd as doubles.

    Raises
    ------
    NotASimulator
        Naming the simulator node and the topic it does not publish.
    NotAController
        Naming the controller node and what it lacks.

    """
    ns, _, name = link.simulator.rpartition('/')
    velocity = rig_topic(link.rig, 'motor/velocity')
    # A motor_sim just (re)started may be seen before all its publishers are: refuse only
    # a node that has not published the velocity for SIM_GRACE s.
    t0 = time.monotonic()
    while velocity not in _published(link, name, ns or '/'):
        if time.monotonic() - t0 >= SIM_GRACE:
            raise NotASimulator(f'{link.simulator} does not publish {velocity}: it is not '
                                'a motor_sim; refusing to drive the rig with it')
        if stop.wait(0.1):
            raise Interrupted('stopped')
    listed = set(link.call(link.params.list_parameters))
    lacking = [n for n in GAIN_NAMES if n not in listed]
    if lacking:
        raise NotAController(f'{link.controller} does not declare {", ".join(lacking)}: it is '
                             'not a pid_controller; refusing to write gains into it')
    desc = link.call(link.params.describe_parameters, GAIN_NAMES)
    wrong = [d.name for d in desc if d.type != ParameterType.PARAMETER_DOUBLE]
    if wrong:
        raise NotAController(f'{link.controller}: {", ".join(wrong)} not of type double: it '
                             'is not a pid_controller; refusing to write gains into it')


def ensure_alone(link: RigLink) -> None:
    """
    Check that the graph has one node of each of the rig's names.

    Two simulators of one name publish the same topics, and a recording interleaves them.  A
    second one is another rig of this namespace in the domain, or a process of this rig killed
    less than a lease ago (the graph forgets it then): waited out like something missing.

    Raises
    ------
    RigFault
        Naming the node that is there more than once.

    """
    for name in (link.simulator, link.controller):
        count = diagnostics.nodes_named(link.node, name)
        if count > 1:
            raise RigFault(f'one {name} ({count} in the graph: another rig of '
                           f'namespace {link.rig} in ROS_DOMAIN_ID '
                           f'{link.node.context.get_domain_id()}, or a killed one not '
                           'forgotten yet)')


def _published(link: RigLink, name: str, namespace: str) -> set[str]:
    """Return the topics node ``namespace/name`` publishes (RigFault: the node is gone)."""
    try:
        return {t for t, _ in link.node.get_publisher_names_and_types_by_node(name, namespace)}
    except NodeNameNonExistentError:
        raise RigFault(f'{link.simulator} gone from the graph') from None


def read_config(link: RigLink, read_plant: bool) -> tuple[dict, dict]:
    """
    Return the rig's plant and controller parameters as declared by its nodes.

    The plant's only with ``read_plant`` (else ``{}``: a real rig has no physical parameters
    to read).
    """
    plant = link.get(link.sim, list(cfg.field_specs(cfg.PlantParams))) if read_plant else {}
    ctrl = link.get(link.params, list(cfg.field_specs(cfg.ControllerParams)))
    return plant, ctrl


def ensure_ticking(link: RigLink, stop: threading.Event, fresh: float | None) -> None:
    """
    Make sure the loop ticks: within the last 2 s, or after ``fresh`` (monotonic) when given.

    A controller that never had a setpoint holds the loop (lockstep waits for it): the
    setpoint 0 starts it at rest.  RigFault when no tick comes within 5 s of it.
    """
    rec = link.recorder

    def ticking(within: float) -> bool:
        return rec.alive(within) if fresh is None else rec.arrived_since(fresh)

    if ticking(2.0):
        return
    link.publish_setpoint(0.0)
    t1 = time.monotonic()
    while not ticking(1.0):
        if time.monotonic() - t1 > 5.0:
            raise RigFault(f'{link.simulator} publishing ticks')
        if stop.wait(0.05):
            raise Interrupted('stopped')
