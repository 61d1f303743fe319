# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
A rig on one host, the tuner on another: two network namespaces joined by a veth pair.

The rig (``motor_sim`` + ``pid_controller`` in lockstep, namespace ``/far``) runs in one
namespace, the ``ga_tuner`` in the other; each has only its loopback and its end of the link
(``10.231.0.1/30`` and ``10.231.0.2/30``, addresses of no real network), so every sample between
them crosses the link: discovery by ``ROS_STATIC_PEERS`` (the peer's address) with
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (no multicast anywhere), Fast DDS's shared-memory
transport off (``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``: ``/dev/shm`` is shared by the namespaces).
A full tuning of 4 live evaluations must give the model's responses (lockstep) to 1e-9, and the
link's counters must show the traffic.  Skipped where namespaces cannot be made (not root, no
``ip``); the namespaces and the link are deleted whatever happens.
"""

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
import yaml
from dcmotor_ros.testing.nodes import NodeProcess

from dcmotor_ros.core.config import ControllerParams, PlantParams
from dcmotor_ros.core.objective import Objective
from dcmotor_ros.core.simulate import Scenario, simulate
from dcmotor_ros.hil import bag
from dcmotor_ros.hil.supervisor import rig_commands

pytestmark = [pytest.mark.ros, pytest.mark.slow]

RIG_ADDR, TUNER_ADDR = '10.231.0.1', '10.231.0.2'
HORIZON = 0.3


def _ip(*args, check=True):
    return subprocess.run(['ip', *args], capture_output=True, text=True, timeout=30,
                          check=check)


def _why_not() -> str:
    if shutil.which('ip') is None:
        return 'no `ip` command (iproute2) to create network namespaces'
    if os.geteuid() != 0:
        return 'network namespaces need root'
    return ''


@pytest.fixture
def hosts():
    """Two namespaces joined by a veth pair; deleted at teardown."""
    why = _why_not()
    if why:
        pytest.skip(why)
    tag = f'{os.getpid() % 100000}'
    rig, tuner = f'dcm-rig-{tag}', f'dcm-tuner-{tag}'
    veth_rig, veth_tuner = f'dcmr{tag}', f'dcmt{tag}'
    made = []
    try:
        for ns in (rig, tuner):
            out = _ip('netns', 'add', ns, check=False)
            if out.returncode:
                pytest.skip(f'cannot create a network namespace: {out.stderr.strip()}')
            made.append(ns)
        _ip('link', 'add', veth_rig, 'type', 'veth', 'peer', 'name', veth_tuner)
        for ns, dev, addr in ((rig, veth_rig, RIG_ADDR), (tuner, veth_tuner, TUNER_ADDR)):
            _ip('link', 'set', dev, 'netns', ns)
            _ip('-n', ns, 'addr', 'add', f'{addr}/30', 'dev', dev)
            _ip('-n', ns, 'link', 'set', dev, 'up')
            _ip('-n', ns, 'link', 'set', 'lo', 'up')
        yield {'rig': rig, 'tuner': tuner, 'dev': veth_rig}
    finally:
        for ns in made:  # deleting a namespace deletes its end of the veth pair, and the pair
            _ip('netns', 'delete', ns, check=False)
        _ip('link', 'delete', veth_rig, check=False)  # if it never moved into a namespace


def _env(base: dict, peer: str) -> dict:
    env = dict(base)
    env.update(ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_STATIC_PEERS=peer,
               FASTDDS_BUILTIN_TRANSPORTS='UDPv4', RMW_IMPLEMENTATION='rmw_fastrtps_cpp')
    return env


def _link_bytes(ns: str, dev: str) -> tuple[int, int]:
    stats = json.loads(_ip('-n', ns, '-s', '-j', 'link', 'show', 'dev', dev).stdout)[0]
    return stats['stats64']['tx']['bytes'], stats['stats64']['rx']['bytes']


def test_a_rig_on_another_host_equals_the_model(hosts, ros_env, tmp_path):
    rig_env = _env(ros_env, TUNER_ADDR)
    tuner_env = _env(ros_env, RIG_ADDR)
    netns = ['ip', 'netns', 'exec']
    procs = [NodeProcess(netns + [hosts['rig']] + cmd, rig_env)
             for _, cmd in rig_commands('/far', lockstep=True)]
    out = tmp_path / 'out'
    params = tmp_path / 'ga_tuner.yaml'
    params.write_text(yaml.safe_dump({'ga_tuner': {'ros__parameters': {
        'mode': 'hil', 'rigs': ['/far'], 'population_size': 4, 'max_generations': 1,
        'horizon': HORIZON, 'seed': 5, 'wait_timeout': 90.0, 'output_dir': str(out)}}}))
    try:
        tuner = NodeProcess(netns + [hosts['tuner'], sys.executable, '-m',
                                     'dcmotor_ros.ga_tuner_node', '--ros-args', '--params-file',
                                     str(params)], tuner_env)
        procs.append(tuner)
        assert tuner.wait_exit(timeout=240) == 0, tuner.output() + ''.join(
            p.output() for p in procs[:2])
        tx, rx = _link_bytes(hosts['rig'], hosts['dev'])
    finally:
        for p in reversed(procs):
            p.close()
    doc = json.loads((out / 'results.json').read_text())
    evs = bag.read_evaluations(doc['bags'][0])
    assert len(evs) == 4 and all(e.valid and e.rig == '/far' for e in evs), evs
    samples = Scenario(horizon=HORIZON).samples(1e-3)
    for ev in evs:
        rec = bag.read_recording(doc['bags'][0], ev)
        ref = simulate(PlantParams(), ControllerParams(), np.array([ev.gains]),
                       Scenario(horizon=HORIZON))
        assert len(rec) == samples == ref.t.size
        np.testing.assert_allclose(rec.velocity, ref.velocity[0], rtol=0, atol=1e-9)
        np.testing.assert_allclose(rec.voltage, ref.voltage[0], rtol=0, atol=1e-9)
        assert ev.cost == pytest.approx(Objective.parse('itae').score_response(ref)[0],
                                        rel=1e-12)
    # Every tick's samples crossed the link (4 messages of at least 12 bytes per tick, one way).
    assert tx > 4 * 12 * 4 * samples and rx > 0, (tx, rx)
