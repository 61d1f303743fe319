# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Identification of rigs that are not the model: friction, delay, sensor noise, and too little data.

The recordings are the calibrated mode's identification experiments (steps of 1, -1, 0.25,
-0.25 and 0.05 times the setpoint, the paper's gains), simulated on a rig with ``simulate()``
(its seeded sensor noise inside the loop, as the live rig has it); the identification starts
from the paper's drive and fits every parameter of DEFAULT_FREE.
"""

import dataclasses
import json
import math

import numpy as np
import pytest

from dcmotor_ros.cli import main
from dcmotor_ros.commands.simulate import response_json
from dcmotor_ros.core.config import ControllerParams, PAPER_GAINS, PlantParams, field_specs
from dcmotor_ros.core.errors import FitError, IdentificationError
from dcmotor_ros.core.identify import StepTest, identify
from dcmotor_ros.core.simulate import DEFAULT_SETPOINT, simulate
from dcmotor_ros.hil.calibration import experiments
from dcmotor_ros.hil.settings import TunerSettings

#: Slow (identifications of three rigs: about 90 s of CPU): make test, not make check.
pytestmark = pytest.mark.slow

CTRL = ControllerParams()
RIGS = {
    'light': PlantParams(inertia=0.05),
    'heavy': PlantParams(inertia=1.0, viscous_friction=0.3, coulomb_friction=8.0,
                         breakaway_friction=10.0),
    'laggy': PlantParams(inertia=1.0, viscous_friction=0.3, coulomb_friction=8.0,
                         breakaway_friction=10.0, command_delay=2, velocity_noise_std=0.05,
                         noise_seed=3),
}
#: The mode's default experiments (calibration_steps), 1 s each.
STEPS = TunerSettings().calibration_steps


def _recordings(rig, horizon=1.0):
    return [StepTest.simulated(rig, CTRL, PAPER_GAINS['itae'], s, f'e{i}')
            for i, s in enumerate(experiments(STEPS, DEFAULT_SETPOINT, horizon))]


@pytest.fixture(scope='module')
def identified():
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = identify(_recordings(RIGS[name]), PlantParams())
        return cache[name]
    return get


@pytest.mark.parametrize('name', sorted(RIGS))
def test_the_model_s_rules_and_ranges_hold(identified, name):
    result = identified(name)
    p = result.params
    assert p.breakaway >= p.coulomb_friction
    assert p.breakaway_friction == 0.0 or p.breakaway_friction >= p.coulomb_friction
    for field, spec in field_specs(PlantParams).items():
        v = getattr(p, field)
        assert spec['ge'] is None or v >= spec['ge'], field
        assert spec['le'] is None or v <= spec['le'], field


#: Known, open: under the controller's current-limit law (back-emf compensation and slew limit)
#: the heavy rig's fit misses its command delay (0 for 1) and with it the inertia (0.988 for 1,
#: its interval 0.9876-0.9891).
KNOWN = pytest.mark.xfail(strict=True, reason='the identification under the current-limit '
                          'law: heavy rig delay 0 for 1')


def _known(*names):
    return [pytest.param(n, marks=KNOWN) if n in names else n for n in sorted(RIGS)]


@pytest.mark.parametrize('name', _known('heavy'))
def test_the_rig_is_recovered(identified, name):
    truth, got = RIGS[name], identified(name).identified
    assert got['command_delay'] == truth.command_delay
    assert got['inertia'] == pytest.approx(truth.inertia, rel=0.05)
    for field in ('viscous_friction', 'coulomb_friction'):
        assert got[field] == pytest.approx(getattr(truth, field), rel=0.25, abs=1e-6), field
    assert got['armature_resistance'] == pytest.approx(truth.armature_resistance, rel=0.05)
    assert got['motor_constant'] == pytest.approx(truth.motor_constant, rel=0.05)


@pytest.mark.parametrize('name', _known('heavy'))
def test_intervals_cover_the_truth_and_are_never_zero_width(identified, name):
    truth, result = RIGS[name], identified(name)
    with_interval = 0
    for e in result.estimates.values():
        if e.status != 'identified':
            assert math.isnan(e.std) and all(math.isnan(c) for c in e.ci95), e
            assert e.reason, e
            assert (e.name in result.skipped) == (e.status != 'searched')
            continue
        with_interval += 1
        lo, hi = e.ci95
        spec = field_specs(PlantParams)[e.name]
        # Within the field's range: positive for a field > 0, reaching 0 at most for one >= 0
        # (the laggy rig's dead zone of 0, identified at 3e-5 V: [0, 2e-4]).
        assert (lo > 0.0 if spec['gt'] is not None else lo >= spec['ge']), e
        assert lo < e.value < hi, e
        want = truth.breakaway if e.name == 'breakaway_friction' else getattr(truth, e.name)
        assert lo <= want <= hi, (e, want)
    assert with_interval >= 3


def test_parameters_the_light_rig_does_not_excite_are_flagged(identified):
    e = identified('light').estimates
    for name in ('viscous_friction', 'coulomb_friction', 'breakaway_friction',
                 'converter_dead_zone'):
        assert e[name].status == 'at_bound', e[name]
        assert e[name].value == pytest.approx(0.0, abs=1e-9)
    assert e['stribeck_velocity'].status == 'not_identifiable'
    assert 'breakaway_friction exceeds coulomb_friction' in e['stribeck_velocity'].reason
    assert e['command_delay'].status == 'searched'
    assert e['inertia'].status == 'identified'


@KNOWN
def test_friction_of_the_heavy_rig_is_identified_with_breakaway_above_coulomb(identified):
    e = identified('heavy').estimates
    assert e['breakaway_friction'].status == 'identified'
    assert e['breakaway_friction'].value == pytest.approx(10.0, rel=0.05)
    assert e['breakaway_friction'].value > e['coulomb_friction'].value
    assert e['converter_dead_zone'].status == 'at_bound'


def test_three_samples_are_refused():
    rec = _recordings(RIGS['heavy'], horizon=0.002)[:1]
    assert len(rec[0]) == 3
    with pytest.raises(IdentificationError, match='too few samples: 3 tick'):
        identify(rec, PlantParams())


def test_flat_recordings_are_refused():
    flat = [StepTest(np.zeros(301), np.zeros(301), np.zeros(301), PAPER_GAINS['itae'], CTRL,
                     s, 'flat') for s in experiments((1.0,), DEFAULT_SETPOINT, 0.3)]
    with pytest.raises(IdentificationError, match='no excitation'):
        identify(flat, PlantParams())


def test_nothing_identifiable_is_a_fit_error():
    # Without static friction above Coulomb the Stribeck velocity shapes nothing.
    with pytest.raises(FitError, match='stribeck_velocity'):
        identify(_recordings(RIGS['light'], horizon=0.3), PlantParams(), ['stribeck_velocity'])


def _json_file(path, rig, horizon):
    g = dict(zip(('kp', 'ki', 'kd', 'wd'), PAPER_GAINS['itae']))
    scenario = experiments((1.0,), DEFAULT_SETPOINT, horizon)[0]
    r = simulate(rig, CTRL, [PAPER_GAINS['itae']], scenario)
    doc = response_json(r, {}, g)
    doc['controller'] = dataclasses.asdict(CTRL)
    path.write_text(json.dumps(doc))
    return str(path)


def test_cli_refuses_three_samples_with_exit_2(tmp_path, capsys):
    f = _json_file(tmp_path / 'short.json', RIGS['heavy'], 0.002)
    assert main(['identify', f, '--out', str(tmp_path / 'o'), '--quiet']) == 2
    assert 'too few samples: 3 tick' in capsys.readouterr().err
    assert not (tmp_path / 'o').exists()


def test_cli_exits_1_when_nothing_is_identifiable(tmp_path, capsys):
    f = _json_file(tmp_path / 'r.json', RIGS['light'], 0.3)
    rc = main(['identify', f, '--out', str(tmp_path / 'o'), '--free', 'stribeck_velocity',
               '--quiet'])
    assert rc == 1
    assert 'identify none of stribeck_velocity' in capsys.readouterr().err


def test_cli_writes_the_flags(tmp_path, capsys):
    f = _json_file(tmp_path / 'r.json', RIGS['light'], 0.5)
    out = tmp_path / 'o'
    assert main(['identify', f, '--out', str(out), '--free',
                 'inertia,coulomb_friction,breakaway_friction,stribeck_velocity',
                 '--quiet']) == 0
    doc = json.loads((out / 'identify.json').read_text())
    assert doc['status']['inertia'] == 'identified' and None not in doc['ci95']['inertia']
    assert doc['status']['coulomb_friction'] == 'at_bound'
    assert doc['ci95']['coulomb_friction'] == [None, None]
    assert doc['status']['stribeck_velocity'] == 'not_identifiable'
    yaml_text = (out / 'identified.yaml').read_text()
    assert '# at_bound, no interval: at 0, its lower bound' in yaml_text
    assert '# identified, 95 % interval [' in yaml_text
    captured = capsys.readouterr()
    assert 'warning: stribeck_velocity: not_identifiable' in captured.err
    assert 'none: at_bound' in captured.out
