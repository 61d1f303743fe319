# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The free ROS domain a command or a test session picks: never one that another process holds.

Children of this test pick with one and the same random order, so without the reservation they
would all take the first domain of it: none of them has a DDS participant up to bind its ports.
"""

import random
import socket
import subprocess
import sys

import pytest

from dcmotor_ros.hil import processes as pr

PICK = ('import random, sys\n'
        'from dcmotor_ros.hil.processes import free_domain_id\n'
        'print(free_domain_id(random.Random(7)), flush=True)\n'
        'sys.stdin.read()\n')


def _picker():
    """Start a process that picks a domain in the order of seed 7 and holds it until stdin ends."""
    proc = subprocess.Popen([sys.executable, '-c', PICK], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    assert line.strip().isdigit(), f'the picker printed {line!r}'
    return proc, int(line)


def _end(procs):
    for proc in procs:
        proc.stdin.close()
        assert proc.wait(10) == 0
        proc.stdout.close()


def test_processes_picking_in_the_same_order_get_different_domains():
    procs = []
    try:
        for _ in range(4):
            procs.append(_picker())
        domains = [d for _, d in procs]
        first = domains[0]
        assert len(set(domains)) == len(domains), domains
    finally:
        _end([p for p, _ in procs])
    # A reservation ends with its process: the order's first domain is free again.
    again, = [_picker()]
    try:
        assert again[1] == first
    finally:
        _end([again[0]])


def test_a_domain_with_a_bound_port_is_not_picked():
    proc, first = _picker()
    _end([proc])
    participant = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        participant.bind(('127.0.0.1', 7400 + 250 * first + 10))  # participant 0's unicast port
        proc, domain = _picker()
        _end([proc])
    finally:
        participant.close()
    assert domain != first


def test_one_process_never_gets_its_own_domain_twice():
    rng = random.Random(3)
    picked = [pr.free_domain_id(rng) for _ in range(5)]
    assert len(set(picked)) == 5
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as other, pytest.raises(OSError):
        other.bind(('0.0.0.0', 7400 + 250 * picked[0] + pr.RESERVATION_OFFSET))
