# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Faults of the processes: signals to ``dcmotor hil`` and ``dcmotor bringup``, a killed child.

Real processes on real DDS, in the session's domain.  A command's children are found by
scanning ``/proc`` for the ``DCMOTOR_PARENT_PID`` and ``ROS_DOMAIN_ID`` in their environment,
so an orphan is seen even after its parent is gone (reparented, with another ppid).
"""

import json
import os
import re
import signal
import sys

import pytest
from dcmotor_ros.testing.nodes import NodeProcess, START_TIMEOUT, wait_until

from dcmotor_ros.hil import bag
from dcmotor_ros.hil import supervisor as sv

pytestmark = pytest.mark.ros

#: Seconds within which no process of a stopped or killed command may be left .
GONE = 5.0
#: A tuning run that lasts long enough to be stopped in the middle.
LONG_RUN = ('--population', '4', '--generations', '50', '--horizon', '0.2')


def children(parent: int) -> dict[int, str]:
    """Return ``{pid: command line}`` of the live processes that ``parent`` started."""
    domain = os.environ['ROS_DOMAIN_ID']
    out = {}
    for entry in os.listdir('/proc'):
        if not entry.isdigit():
            continue
        try:
            with open(f'/proc/{entry}/environ', 'rb') as fh:
                env = dict(v.split(b'=', 1) for v in fh.read().split(b'\0') if b'=' in v)
            with open(f'/proc/{entry}/cmdline', 'rb') as fh:
                cmd = fh.read().replace(b'\0', b' ').decode(errors='replace')
        except OSError:  # gone meanwhile, or not ours
            continue
        if env.get(b'DCMOTOR_PARENT_PID') == str(parent).encode() and \
                env.get(b'ROS_DOMAIN_ID') == domain.encode() and cmd:
            out[int(entry)] = cmd
    return out


def dcmotor(*args: str) -> NodeProcess:
    """Start ``dcmotor ARGS`` from this checkout, in the session's domain."""
    cmd = [sys.executable, '-m', 'dcmotor_ros.cli', *args]
    if args[0] == 'hil':
        cmd += ['--domain-id', os.environ['ROS_DOMAIN_ID']]
    return NodeProcess(cmd, dict(os.environ))


def assert_none_left(parent: int) -> None:
    wait_until(lambda: not children(parent), GONE, f'no process of {parent} left')


def wait_children(proc: NodeProcess, pattern: str, count: int) -> dict[int, str]:
    """Wait until ``count`` children of ``proc`` match ``pattern``; return those."""
    found = {}

    def enough() -> bool:
        found.clear()
        found.update({p: c for p, c in children(proc.proc.pid).items() if re.search(pattern, c)})
        return len(found) >= count

    wait_until(enough, START_TIMEOUT, f'{count} children matching {pattern!r}', alive=proc)
    return found


def test_sigterm_stops_dcmotor_hil_as_ctrl_c_does(tmp_path):
    out = tmp_path / 'run'
    proc = dcmotor('hil', *LONG_RUN, '--out', str(out))
    try:
        proc.wait_output(r'ga_tuner: generation \d', timeout=120)  # one is checkpointed
        assert len(children(proc.proc.pid)) == 3  # motor_sim, pid_controller, ga_tuner
        assert proc.stop(signal.SIGTERM, timeout=90) == 143, proc.output()
        assert_none_left(proc.proc.pid)
        text = proc.output()
        assert 'interrupted by SIGTERM' in text and 'Traceback' not in text, text
        log = (out / 'logs' / 'ga_tuner.log').read_text()
        assert 'interrupted: the bag is closed' in log, log
        assert (out / 'checkpoint.json').is_file()
        evs = bag.read_evaluations(str(out / 'bag'))  # closed: readable
        assert len(evs) >= 4 and all(e.valid for e in evs)
    finally:
        proc.close()


def test_sigkill_of_dcmotor_hil_leaves_no_process(tmp_path):
    proc = dcmotor('hil', *LONG_RUN, '--out', str(tmp_path / 'run'))
    try:
        found = wait_children(proc, r'ga_tuner_node|motor_sim_node|pid_controller_node', 3)
        assert len(found) == 3
        proc.stop(signal.SIGKILL)
        assert_none_left(proc.proc.pid)
    finally:
        proc.close()


def test_sighup_stops_a_live_evaluation_with_code_129(tmp_path):
    proc = dcmotor('hil', '--gains', '9.917', '7.689', '3.804', '2.019', '--horizon', '1000',
                   '--out', str(tmp_path / 'run'))
    try:
        wait_children(proc, r'motor_sim_node|pid_controller_node', 2)
        assert proc.stop(signal.SIGHUP, timeout=60) == 129, proc.output()
        assert_none_left(proc.proc.pid)
        assert 'Traceback' not in proc.output(), proc.output()
    finally:
        proc.close()


def test_a_killed_rig_process_is_named_restarted_and_its_evaluation_retried(tmp_path):
    # One run, each node of the rig killed once: the simulator after generation 0, the
    # controller after generation 1.  A restarted controller picks the lockstep loop up where
    # the dead one left it: the simulator's tick gate publishes the pending tick again for it
    # (dcmotor_ros.ros.lockstep).
    out = tmp_path / 'run'
    proc = dcmotor('hil', '--population', '4', '--generations', '3', '--horizon', '0.2',
                   '--out', str(out))
    deaths = []
    try:
        for generation, node in enumerate(('motor_sim', 'pid_controller')):
            proc.wait_output(rf'ga_tuner: generation {generation}:', timeout=120)
            (pid,) = wait_children(proc, rf'{node}_node', 1)
            os.kill(pid, signal.SIGKILL)
            deaths.append(f'{node} of /rig0 (pid {pid}) killed by SIGKILL')
            proc.wait_output(re.escape(deaths[-1]) + '; restarted', timeout=GONE)
        assert proc.wait_exit(timeout=180) == 0, proc.output()
    finally:
        proc.close()
    doc = json.loads((out / 'results.json').read_text())
    counts = doc['evaluation_counts']
    assert counts['failed'] == 0 and counts['rejected'] == 0, counts
    evs = bag.read_evaluations(doc['bags'][0])
    assert len(evs) == doc['evaluations'] and all(e.valid for e in evs)
    log = (out / 'logs' / 'ga_tuner.log').read_text()
    # The tuner is told of each death, and every attempt it drops blames one: never a timeout
    # of a call to the dead process, nor a wait for ticks it does not answer.
    for death in deaths:
        assert f'rig /rig0: {death}' in log, log
    retries = [line for line in log.splitlines() if 'retrying' in line]
    assert len(retries) == counts['retries'], log
    assert all(any(death in line for death in deaths) for line in retries), retries


def test_bringup_sigterm_stops_every_node(tmp_path):
    proc = dcmotor('bringup', '--lockstep', '--ns', 'faults')
    try:
        wait_children(proc, r'motor_sim_node|pid_controller_node', 2)
        proc.wait_output(r'\[faults\.motor_sim\]')
        proc.wait_output(r'\[faults\.pid_controller\]')
        assert proc.stop(signal.SIGTERM) == 143, proc.output()
        assert_none_left(proc.proc.pid)
        text = proc.output()
        assert 'exit codes of the nodes [0, 0]' in text and 'Traceback' not in text, text
    finally:
        proc.close()


def test_bringup_sigkill_leaves_no_node(tmp_path):
    proc = dcmotor('bringup', '--ns', 'faults')
    try:
        wait_children(proc, r'motor_sim_node|pid_controller_node', 2)
        proc.stop(signal.SIGKILL)
        assert_none_left(proc.proc.pid)
    finally:
        proc.close()


def test_gains_whose_arithmetic_overflows_are_refused_at_once(tmp_path):
    # With these gains kd * wd overflows and a controller would command NaN; they are beyond
    # the schema's bounds: one line naming the gain and its rule, exit code 2, no process
    # started (the bounds keep the arithmetic finite, so a loop cannot command NaN:
    # test_faults_nodes.py).
    out = tmp_path / 'run'
    proc = dcmotor('hil', '--gains', '1e308', '1e308', '1e308', '1e308', '--realtime',
                   '--horizon', '1', '--out', str(out))
    try:
        assert proc.wait_exit(timeout=60) == 2, proc.output()
        lines = proc.output().strip().splitlines()
        assert lines == ['dcmotor hil: error: --gains: kp: must be a finite number >= 0 and '
                         '<= 10000, got 1e+308'], lines
        assert not out.exists()
        assert_none_left(proc.proc.pid)
    finally:
        proc.close()


def test_a_rig_process_is_restarted_at_most_max_restarts_times(tmp_path):
    system = sv.Supervisor(dict(os.environ), str(tmp_path), max_restarts=2, log=lambda t: None)
    crash = [sys.executable, '-c', 'import os, signal; os.kill(os.getpid(), signal.SIGKILL)']
    child = system.start('crasher of /r', crash, rig='/r')
    deaths = []

    def on_death(c: sv.Child, code: int, text: str) -> None:
        deaths.append(text)
        if len(deaths) == 3:
            system.wake()

    system.on_death.append(on_death)
    try:
        assert system.serve(lambda c, code: False) == (None, None)
    finally:
        system.stop()
    assert child.starts == 3
    assert re.fullmatch(r'crasher of /r \(pid \d+\) killed by SIGKILL; restarted \(1/2 '
                        r'restarts of /r\)', deaths[0]), deaths
    assert deaths[1].endswith('restarted (2/2 restarts of /r)'), deaths
    assert deaths[2].endswith('/r restarted 2 times already: left down'), deaths
