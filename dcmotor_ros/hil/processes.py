# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The isolated ROS domain the processes of ``dcmotor hil`` run in.

:func:`isolated_env` picks a free ``ROS_DOMAIN_ID`` on this machine and sets
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, so the rigs and the tuner never meet a controller
elsewhere on the network.  The processes themselves are started and watched by
:mod:`dcmotor_ros.hil.supervisor`.
"""

from __future__ import annotations

import os
import random
import socket

__all__ = ['free_domain_id', 'isolated_env', 'package_root']

#: Domain ids usable with Fast DDS's default port mapping (7400 + 250 d + offsets < 32768).
DOMAINS = range(1, 102)

#: The port of a domain's range (7400 + 250 d + this) that reserves it.  The RTPS mapping uses
#: offsets 0 and 1 (multicast) and 10 + 2 p, 11 + 2 p (unicast, participant p): 2..9 are free.
RESERVATION_OFFSET = 7

#: The sockets that hold this process's domains, open until the process ends.
_RESERVATIONS: dict[int, socket.socket] = {}


def package_root() -> str:
    """Return the directory that holds the ``dcmotor_ros`` package being run."""
    import dcmotor_ros
    return os.path.dirname(os.path.dirname(os.path.abspath(dcmotor_ros.__file__)))


def _bound_udp_ports() -> set[int]:
    ports = set()
    for name in ('/proc/net/udp', '/proc/net/udp6'):
        try:
            with open(name, encoding='ascii') as fh:
                next(fh)
                for line in fh:
                    local = line.split()[1]
                    ports.add(int(local.rsplit(':', 1)[1], 16))
        except (OSError, StopIteration, ValueError, IndexError):
            continue
    return ports


def free_domain_id(rng: random.Random | None = None) -> int:
    """
    Return a ROS domain id that no DDS participant on this machine is using, reserved.

    A domain is taken when a UDP port of its range (7400 + 250 d ... + 249, the RTPS port
    mapping) is bound or this process holds it already; the candidates are tried in random
    order (``rng``).  The domain returned is reserved by binding its port ``RESERVATION_OFFSET``
    until this process ends: two processes that look for a free domain at the same moment (two
    runs of ``dcmotor hil`` started together) cannot get the same one, although neither has
    a participant up yet.
    """
    rng = rng or random.Random()
    bound = _bound_udp_ports()
    candidates = [d for d in DOMAINS if d not in _RESERVATIONS]
    rng.shuffle(candidates)
    for d in candidates:
        base = 7400 + 250 * d
        if any(base <= p < base + 250 for p in bound):
            continue
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind(('0.0.0.0', base + RESERVATION_OFFSET))
        except OSError:  # reserved by another process since the ports were read
            sock.close()
            continue
        _RESERVATIONS[d] = sock
        return d
    raise RuntimeError('no free ROS domain id on this machine (all of 1..101 in use)')


def isolated_env(domain_id: int | None = None, network: bool = False,
                 base: dict | None = None) -> dict:
    """
    Environment of the processes of one HIL run.

    Parameters
    ----------
    domain_id : int, optional
        Use this domain (default: a free one, reserved for this process: see
        :func:`free_domain_id`).
    network : bool
        Allow discovery beyond this machine (``ROS_AUTOMATIC_DISCOVERY_RANGE`` left as the
        caller's, default SUBNET); otherwise LOCALHOST.
    base : dict, optional
        Environment to start from (default: ``os.environ``).

    """
    env = dict(os.environ if base is None else base)
    env['ROS_DOMAIN_ID'] = str(free_domain_id() if domain_id is None else domain_id)
    if not network:
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        env.pop('ROS_STATIC_PEERS', None)
    env.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    env['PYTHONUNBUFFERED'] = '1'
    root = package_root()
    env['PYTHONPATH'] = os.pathsep.join(p for p in (root, env.get('PYTHONPATH')) if p)
    return env
