# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Real-time scheduling of the node processes: the parameters' rules, what a node sets, refusals.

No timing is asserted here (``bench/bench_hil.py --load 2 --rt-priority 50`` measures what the
scheduling buys): the tests read the policy and the cores of every thread of a node process
from ``/proc`` and the node's own words.
"""

import argparse
import ctypes
import gc
import os
import signal
import sys

import pytest
from dcmotor_ros.testing.nodes import NodeProcess, START_TIMEOUT

from dcmotor_ros.commands import _args, bringup
from dcmotor_ros.core import config as cfg
from dcmotor_ros.core.errors import ConfigError
from dcmotor_ros.ros import realtime

_PR_CAPBSET_DROP, _CAP_SYS_NICE = 24, 23
#: Drops CAP_SYS_NICE from the bounding set, then becomes the node: a root process that may not
#: change its scheduling (its rtprio limit is 0 unless the machine raised it).
WITHOUT_CAP_SYS_NICE = (
    'import ctypes, os, sys\n'
    'libc = ctypes.CDLL(None, use_errno=True)\n'
    f'if libc.prctl({_PR_CAPBSET_DROP}, {_CAP_SYS_NICE}, 0, 0, 0) != 0:\n'
    '    sys.exit(f"PR_CAPBSET_DROP: errno {ctypes.get_errno()}")\n'
    'os.execv(sys.executable, [sys.executable, *sys.argv[1:]])\n')


def _threads(pid):
    """Return ``(policy, cores)`` of every thread of process ``pid``."""
    out = []
    for tid in os.listdir(f'/proc/{pid}/task'):
        try:
            out.append((os.sched_getscheduler(int(tid)), os.sched_getaffinity(int(tid))))
        except ProcessLookupError:
            pass
    return out


def _can_drop_cap_sys_nice():
    libc = ctypes.CDLL(None, use_errno=True)
    return libc.prctl(23, _CAP_SYS_NICE, 0, 0, 0) == 1  # PR_CAPBSET_READ: still in the set


@pytest.mark.parametrize('text, cores', [('', ()), ('1', (1,)), ('0,2', (0, 2)),
                                         ('0-3', (0, 1, 2, 3)), (' 3, 1-2 ', (1, 2, 3)),
                                         ('2,2', (2,))])
def test_cpu_lists_read_as_linux_writes_them(text, cores):
    assert cfg.parse_cpulist(text) == cores
    assert cfg.parse_cpulist(cfg.format_cpulist(cores)) == cores


@pytest.mark.parametrize('text', ['a', '1-', '3-1', '-1', '1,,2', '1.5'])
def test_a_bad_cpu_list_is_refused_by_the_schema(text):
    with pytest.raises(ConfigError, match=r"cpu_affinity: must be a CPU list such as") as got:
        cfg.from_mapping(cfg.SimNodeParams, {'cpu_affinity': text})
    assert 'is not a core number or a range' in str(got.value)


@pytest.mark.parametrize('value', [-1, 100])
def test_a_priority_out_of_range_is_refused(value):
    with pytest.raises(ConfigError, match=r'realtime_priority: must be an integer >= 0 and '
                                          r'<= 99, got ' + str(value)):
        cfg.from_mapping(cfg.ControllerNodeParams, {'realtime_priority': value})


def test_a_core_given_as_a_number_says_to_quote_it():
    with pytest.raises(ConfigError, match='''cpu_affinity: must be a string, got 1 .*"'1'"'''):
        cfg.from_mapping(cfg.SimNodeParams, {'cpu_affinity': 1})


def test_an_unknown_core_applies_nothing():
    before = os.sched_getaffinity(0)
    beyond = max(before) + 1
    with pytest.raises(ConfigError, match=f'cpu_affinity: core {beyond} is not one this '
                                          'process may run on'):
        realtime.apply(0, (min(before), beyond), False)
    assert os.sched_getaffinity(0) == before


def test_a_priority_in_lockstep_is_refused_before_anything_is_set():
    params = cfg.SimNodeParams(realtime_priority=10, mode='lockstep')
    with pytest.raises(ConfigError, match='realtime_priority: 10 is for real time only'):
        realtime.configure(params, real_time=False, warn=pytest.fail)
    assert os.sched_getscheduler(0) == os.SCHED_OTHER


def test_the_collector_collects_between_ticks_only_when_due():
    was = gc.isenabled()
    gc.disable()
    try:
        collector = realtime.TickCollector()
        gc.collect()
        collected = gc.get_stats()[0]['collections']
        collector.after_tick()  # nothing allocated: not due
        assert gc.get_stats()[0]['collections'] == collected
        junk = [[] for _ in range(gc.get_threshold()[0] + 10)]  # container allocations
        collector.after_tick()
        assert gc.get_stats()[0]['collections'] == collected + 1
        del junk
    finally:
        if was:
            gc.enable()


def _parse(parser_of, argv):
    parser = argparse.ArgumentParser()
    parser_of(parser)
    return parser.parse_args(argv)


def test_bringup_passes_the_scheduling_to_both_nodes_of_every_rig():
    args = _parse(bringup.add_arguments, ['--rt-priority', '50', '--cpu', '1', '--lock-memory',
                                          '--ns', 'a', '--ns', 'b'])
    argvs = bringup.commands(args)
    assert len(argvs) == 4
    for argv in argvs:
        assert argv[-6:] == ['-p', 'realtime_priority:=50', '-p', "cpu_affinity:='1'",
                             '-p', 'lock_memory:=true']
    # Only what is given: the nodes' files keep their say otherwise.
    args = _parse(bringup.add_arguments, [])
    assert not any('realtime_priority' in a for argv in bringup.commands(args) for a in argv)


def test_a_priority_for_a_lockstep_rig_is_a_usage_error():
    args = _parse(bringup.add_arguments, ['--lockstep', '--rt-priority', '5'])
    with pytest.raises(_args.UsageError, match='--rt-priority 5: real time only'):
        bringup.commands(args)


@pytest.mark.ros
def test_a_node_runs_every_thread_at_its_priority_on_its_cores(ros_env):
    core = max(os.sched_getaffinity(0))
    procs = [NodeProcess(node, ros_env, ['-p', 'realtime_priority:=5',
                                         '-p', f"cpu_affinity:='{core}'",
                                         '-p', 'lock_memory:=true', *extra])
             for node, extra in (('motor_sim', []), ('pid_controller', []))]
    try:
        for proc in procs:
            proc.wait_output(f'SCHED_FIFO 5, cores {core}, memory locked')
            threads = _threads(proc.proc.pid)
            assert len(threads) > 3  # the middleware's threads too
            assert {policy for policy, _ in threads} == {os.SCHED_FIFO}
            assert {frozenset(cores) for _, cores in threads} == {frozenset({core})}
            with open(f'/proc/{proc.proc.pid}/status', encoding='utf-8') as fh:
                locked = [line for line in fh if line.startswith('VmLck:')]
            assert int(locked[0].split()[1]) > 0, locked
        for proc in procs:
            assert proc.stop(signal.SIGTERM) == 0, proc.output()
    finally:
        for proc in procs:
            proc.close()


@pytest.mark.ros
@pytest.mark.parametrize('node', ['motor_sim', 'pid_controller'])
def test_a_node_without_permission_warns_once_and_runs(ros_env, node):
    if not _can_drop_cap_sys_nice():
        pytest.skip('CAP_SYS_NICE is not in this process\'s bounding set')
    cmd = [sys.executable, '-c', WITHOUT_CAP_SYS_NICE, '-m', f'dcmotor_ros.{node}_node',
           '--ros-args', '-p', 'realtime_priority:=50']
    proc = NodeProcess(cmd, ros_env)
    try:
        proc.wait_output('normal priority')
        out = proc.output()
        assert out.count('SCHED_FIFO refused') == 1, out
        assert 'realtime_priority 50: SCHED_FIFO refused (the process has no CAP_SYS_NICE' in out
        assert {policy for policy, _ in _threads(proc.proc.pid)} == {os.SCHED_OTHER}
        assert proc.stop(signal.SIGTERM) == 0, proc.output()
    finally:
        proc.close()


@pytest.mark.ros
@pytest.mark.parametrize('node, ros_args, words', [
    ('motor_sim', ["cpu_affinity:='0,4096'"], 'cpu_affinity: core 4096 is not one this process '
                                              'may run on'),
    ('motor_sim', ['mode:=lockstep', 'realtime_priority:=20'], 'realtime_priority: 20 is for '
                                                               'real time only'),
    ('pid_controller', ['use_sim_time:=true', 'realtime_priority:=20'],
     'realtime_priority: 20 is for real time only'),
    ('pid_controller', ['realtime_priority:=120'], 'realtime_priority: must be an integer'),
])
def test_a_bad_scheduling_stops_the_node_with_one_line(ros_env, node, ros_args, words):
    args = [a for value in ros_args for a in ('-p', value)]
    proc = NodeProcess(node, ros_env, args)
    try:
        assert proc.wait_exit(START_TIMEOUT) == 2, proc.output()
        lines = [line for line in proc.output().splitlines() if line.strip()]
        assert len(lines) == 1, lines
        assert lines[0].startswith(f'{node}: error: ') and words in lines[0], lines
    finally:
        proc.close()
