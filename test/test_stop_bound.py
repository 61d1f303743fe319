# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""A node process ends within its stop bound after a stop signal, wherever its main thread is."""

import os
import signal
import subprocess
import sys

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# A process with the nodes' stop handling whose main thread then stops at once (the flag seen),
# blocks for good in a read that no signal ends (a retried system call), or does so in C with
# the interpreter held.
CHILD = '''
import os, signal, sys
from dcmotor_ros.ros import runtime
for sig in runtime.STOP_SIGNALS:
    signal.signal(sig, runtime._request_stop)
runtime.bound_the_stop('child', 1.0)
read, _ = os.pipe()
print('ready', flush=True)
if sys.argv[1] == 'stops':
    runtime._STOP.wait(60)
    sys.exit(0)
if sys.argv[1] == 'holds':  # blocked in C with the interpreter held: no Python thread runs
    import ctypes
    libc, buf = ctypes.PyDLL(None), ctypes.create_string_buffer(1)
    while True:
        libc.read(read, buf, 1)
os.read(read, 1)
'''


def child(mode: str) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (REPO, os.environ.get(
        'PYTHONPATH')) if p))
    proc = subprocess.Popen([sys.executable, '-c', CHILD, mode], env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout.readline().strip() == 'ready'
    return proc


@pytest.mark.parametrize('sig', [signal.SIGTERM, signal.SIGINT])
def test_a_process_stuck_after_a_stop_signal_ends_after_the_bound(sig):
    proc = child('stuck')
    proc.send_signal(sig)
    try:
        rc = proc.wait(30)  # the bound is 1 s; 30 s only bounds this wait
    finally:
        proc.kill()
    assert rc == 128 + sig
    assert f'child: still stopping 1 s after signal {int(sig)}; ended at once' in \
        proc.stderr.read()


def test_a_process_that_stops_in_time_keeps_its_own_exit():
    proc = child('stops')
    proc.send_signal(signal.SIGTERM)
    try:
        rc = proc.wait(30)
    finally:
        proc.kill()
    assert rc == 0 and 'still stopping' not in proc.stderr.read()


def test_a_process_stuck_holding_the_interpreter_ends_by_the_alarm():
    proc = child('holds')
    proc.send_signal(signal.SIGTERM)
    try:
        rc = proc.wait(30)  # the alarm comes 3 s after the signal
    finally:
        proc.kill()
    assert rc == -signal.SIGALRM
