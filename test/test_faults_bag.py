# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
A tuner killed with SIGKILL keeps its bag: every finished generation reads back with rosbags.

Real processes on real DDS, in the session's domain (``dcmotor hil`` with one lockstep rig).
"""

import os
import signal

import pytest
from dcmotor_ros.testing.nodes import START_TIMEOUT, wait_until
from test_faults_processes import assert_none_left, dcmotor, LONG_RUN, wait_children

from dcmotor_ros.core import ga
from dcmotor_ros.core.errors import CheckpointError
from dcmotor_ros.hil import bag

pytestmark = pytest.mark.ros


def _generations(path) -> int:
    """Return the generations of the checkpoint at ``path`` (0 while there is none)."""
    try:
        run, _ = ga.GA.load(str(path))
    except CheckpointError:  # none yet (it is replaced as a whole: never half written)
        return 0
    return len(run.history)


def test_sigkill_of_the_tuner_keeps_the_finished_generations(tmp_path):
    out = tmp_path / 'run'
    proc = dcmotor('hil', *LONG_RUN, '--out', str(out))
    try:
        (pid,) = wait_children(proc, r'ga_tuner_node', 1)
        wait_until(lambda: _generations(out / 'checkpoint.json') >= 2, 4 * START_TIMEOUT,
                   'a checkpoint of 2 generations', alive=proc)
        os.kill(pid, signal.SIGKILL)
        assert proc.wait_exit(timeout=60) == 1, proc.output()  # the tuner failed
        assert 'killed by SIGKILL' in proc.output(), proc.output()
        assert_none_left(proc.proc.pid)
    finally:
        proc.close()
    run, meta = ga.GA.load(str(out / 'checkpoint.json'))
    path = out / 'bag'
    files = sorted(p.name for p in path.glob('*.mcap'))
    assert len(files) == len(run.history) >= 2, files  # one closed file per generation
    evs = bag.read_evaluations(path)  # rosbags, no recovery step
    assert len(evs) == run.evaluations, (len(evs), run.evaluations)
    assert sorted({e.generation for e in evs}) == list(range(len(run.history)))
    assert all(e.valid for e in evs)
    counts = bag.bag_topics(path)
    assert counts['/ga_tuner/evaluation'][1] == run.evaluations
    for ev in evs[-2:]:  # the recordings too, tick for tick
        rec = bag.read_recording(path, ev)
        assert len(rec) == ev.samples
