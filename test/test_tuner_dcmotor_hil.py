# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
``dcmotor hil`` end to end, each run against the model.

Hybrid tuning on two rigs; one live evaluation in lockstep and one in real time.  In a module
of its own: the lockstep rig that test_tuner_hil.py keeps up for its module runs as fast as the
machine allows and would take the cores these runs' loops need (a real-time loop above all).
"""

import dataclasses
import json

import numpy as np
import pytest
from pngs import assert_png, RESPONSE, WIDE
from dcmotor_ros.testing.nodes import dcmotor

from dcmotor_ros.core.config import ControllerParams, PlantParams
from dcmotor_ros.core.metrics import itae
from dcmotor_ros.core.simulate import Scenario, simulate
from dcmotor_ros.hil import bag

pytestmark = pytest.mark.ros

PAPER = (9.917, 7.689, 3.804, 2.019)


def test_dcmotor_hil_gains_in_real_time_records_every_tick(tmp_path):
    # Real time: the simulator holds the latest command, so the loop has one tick of delay and
    # the machine's jitter; how close its ITAE comes to the model's is a figure of the machine
    # (bench/bench_hil.py --cli-tries N prints it), not asserted here.  What must hold: every
    # tick of the horizon recorded, a command recorded for each, and the step followed.  The
    # abort limits are set out of reach: a loaded machine that stalls the controller for a few
    # ticks lets the current run past the derived 1569 A, and the cut recording that the
    # supervisor then makes is another test's subject (test_tuner_safety.py).
    model = simulate(PlantParams(), ControllerParams(), np.array([PAPER]), Scenario(horizon=0.5))
    r = model.reference[0, -1]
    live_json = tmp_path / 'live.json'
    res = dcmotor('hil', '--gains', *map(str, PAPER), '--realtime', '--horizon', '0.5',
                  '--abort-current', '1e5', '--abort-velocity', '1e4',
                  '--json', str(live_json), '--out', str(tmp_path / 'rt'))
    assert res.returncode == 0, res.stdout + res.stderr
    assert 'live loop (/rig0, real time' in res.stdout
    live = json.loads(live_json.read_text())
    t, w = np.asarray(live['t']), np.asarray(live['velocity'])
    assert t.size == model.t.size
    np.testing.assert_allclose(np.diff(t), 1e-3, rtol=0, atol=1e-12)  # every tick
    for key in ('velocity', 'velocity_true', 'current', 'voltage', 'setpoint'):
        assert len(live[key]) == t.size and np.all(np.isfinite(live[key])), key
    assert np.all(np.asarray(live['setpoint']) == r)
    assert abs(w[-1] - model.velocity[0, -1]) < 0.1 * r  # the step was followed
    # The score is the objective's on the recording itself.
    assert live['metrics']['itae'] == pytest.approx(
        float(itae(t, w[None, :], np.full((1, t.size), r))[0]), rel=1e-9)


def test_dcmotor_hil_hybrid_on_two_rigs(tmp_path):
    out = tmp_path / 'demo'
    res = dcmotor('hil', '--mode', 'hybrid', '--rigs', '2', '--model-population-size', '6',
                  '--model-generations', '2', '--horizon', '0.3', '--top-k', '2', '--apply-best',
                  '--out', str(out))
    assert res.returncode == 0, res.stdout + res.stderr
    assert f'results in   {out}/' in res.stdout
    assert 'localhost only' in res.stderr and 'ROS_DOMAIN_ID=' in res.stderr
    doc = json.loads((out / 'results.json').read_text())
    assert len(doc['hybrid']) == 2 and doc['applied'] is True
    for row in doc['hybrid']:
        assert row['status'] == 'valid' and abs(row['gap']) <= 1e-9 * row['model_cost']
    evs = bag.read_evaluations(doc['bags'][0])
    assert {e.rig for e in evs} == {'/rig0', '/rig1'}  # one individual per rig, concurrently
    for name in ('report.md', 'pid_controller.yaml', 'ga_tuner_params.yaml', 'logs/ga_tuner.log'):
        assert (out / name).is_file(), name
    assert_png(out / 'response.png', RESPONSE)
    for name in ('convergence.png', 'model_vs_hil.png'):
        assert_png(out / name, WIDE)
    report = (out / 'report.md').read_text()
    assert 'Hybrid: the model\'s top individuals on the live loop' in report


def test_dcmotor_hil_gains_json_has_the_shape_of_simulate(tmp_path):
    live_json, model_json = tmp_path / 'live.json', tmp_path / 'model.json'
    res = dcmotor('hil', '--gains', *map(str, PAPER), '--horizon', '0.5', '--json',
                  str(live_json), '--out', str(tmp_path / 'one'))
    assert res.returncode == 0, res.stdout + res.stderr
    assert 'live loop (/rig0, lockstep' in res.stdout
    sim = dcmotor('simulate', '--horizon', '0.5', '--json', str(model_json))
    assert sim.returncode == 0, sim.stderr
    a, b = json.loads(live_json.read_text()), json.loads(model_json.read_text())
    # The live file also names the rest of the controller (what dcmotor identify simulates).
    assert [k for k in a if k != 'controller'] == list(b)
    assert list(a['metrics']) == list(b['metrics'])
    assert a['controller'] == dataclasses.asdict(ControllerParams())
    assert a['gains'] == b['gains']
    for key in ('t', 'velocity', 'velocity_true', 'current', 'voltage', 'setpoint'):
        np.testing.assert_allclose(a[key], b[key], rtol=0, atol=1e-9, err_msg=key)
