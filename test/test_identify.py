# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""Identification from recorded closed-loop step responses: the core fit, the bag, the CLI."""

import dataclasses
import json
import math
import os
import re

import numpy as np
import pytest

from dcmotor_ros.cli import main
from dcmotor_ros.commands.simulate import load_config, response_json
from dcmotor_ros.core.config import ControllerParams, PAPER_GAINS, PlantParams
from dcmotor_ros.core.errors import IdentificationError
from dcmotor_ros.core.identify import (StepTest, fit_percent, free_parameters, identify,
                                       interval_digits, predict, validate)
from dcmotor_ros.core.simulate import Scenario, simulate
from dcmotor_ros.hil import bag
from dcmotor_ros.hil.records import Evaluation, Recording

#: A drive that is not the paper's: every fitted parameter off its nominal value.
TRUTH = PlantParams(inertia=2.6, viscous_friction=0.08, armature_resistance=0.0125,
                    motor_constant=1.12)
FREE = ('inertia', 'viscous_friction', 'armature_resistance', 'motor_constant')
CTRL = ControllerParams()
#: Step tests as the tuner makes them: several gain sets (some saturating), several setpoints.
CASES = [(PAPER_GAINS['itae'], 36.652), (PAPER_GAINS['abs_error'], 20.0),
         ((3.0, 1.0, 0.5, 10.0), -30.0), ((6.36, 98.4, 4.54, 1.03), 36.652)]


def _tests(plant=TRUTH, cases=CASES, horizon=0.6):
    return [StepTest.simulated(plant, CTRL, g, Scenario(setpoint=sp, horizon=horizon), f'r{i}')
            for i, (g, sp) in enumerate(cases)]


def _noisy(tests, rng, rel=0.01):
    """Add white measurement noise (rel x each signal's RMS) to recordings, as a sensor would."""
    out = []
    for t in tests:
        noisy = {}
        for sig in ('velocity', 'current', 'voltage'):
            y = t.signal(sig)
            noisy[sig] = y + rng.normal(0.0, rel * math.sqrt(np.mean(y * y)), y.shape)
        out.append(dataclasses.replace(t, **noisy))
    return out


# -- fit % -----------------------------------------------------------------------------------

def test_fit_percent_hand_computed():
    # y - yhat = (0, 0, 1): norm 1; y - mean = (-1, 0, 1): norm sqrt(2).
    assert fit_percent([0.0, 1.0, 2.0], [0.0, 1.0, 1.0]) == pytest.approx(
        100.0 * (1.0 - 1.0 / math.sqrt(2.0)), rel=1e-15)
    assert fit_percent([0.0, 1.0, 2.0], [0.0, 1.0, 2.0]) == 100.0
    assert fit_percent([0.0, 1.0, 2.0], [1.0, 1.0, 1.0]) == 0.0
    assert fit_percent([0.0, 1.0, 2.0], [2.0, 1.0, 0.0]) == pytest.approx(-100.0)
    assert math.isnan(fit_percent([1.0, 1.0], [1.0, 2.0]))


# -- the fit ---------------------------------------------------------------------------------

@pytest.mark.parametrize('truth', [TRUTH, PlantParams(inertia=1.5, armature_resistance=0.008,
                                                      motor_constant=1.3)])
def test_recovers_known_parameters_of_noiseless_closed_loop_responses(truth):
    result = identify(_tests(truth), PlantParams(), FREE)
    for name in FREE:
        got, want = result.identified[name], getattr(truth, name)
        assert got == pytest.approx(want, rel=1e-3, abs=1e-6), name
    # A 1 % bound, for the record; the fit is much closer.
    assert abs(result.identified['inertia'] / truth.inertia - 1) < 0.01
    assert abs(result.identified['armature_resistance'] / truth.armature_resistance - 1) < 0.01
    assert all(f.fitted and f.velocity > 99.9 and f.current > 99.9 for f in result.fits)
    assert result.params.armature_inductance == PlantParams().armature_inductance


def test_starting_point_is_the_nominal_and_unfitted_fields_stay_nominal():
    nominal = PlantParams(tacho_time_constant=0.02)
    truth = dataclasses.replace(TRUTH, tacho_time_constant=0.02)
    result = identify(_tests(truth), nominal, ['inertia', 'armature_resistance',
                                               'motor_constant', 'viscous_friction'])
    assert result.params.tacho_time_constant == 0.02
    assert {k: e.nominal for k, e in result.estimates.items()} == {
        n: getattr(nominal, n) for n in FREE}


def test_validate_on_recordings_not_fitted():
    tests = _tests()
    result = identify(tests[:2], PlantParams(), FREE)
    held = validate(result, tests[2:])
    assert [f.name for f in held] == ['r2', 'r3'] and not any(f.fitted for f in held)
    assert all(f.velocity > 99.9 and f.current > 99.9 for f in held)
    # The nominal model does worse on the same recordings: the fit % can tell them apart.
    nominal = predict(PlantParams(), tests[2:])
    assert fit_percent(tests[2].velocity, nominal[0][0, 0]) < held[0].velocity - 1.0


def test_confidence_intervals_cover_the_truth_and_shrink_with_more_data():
    covered = {n: 0 for n in FREE}
    widths = {1: [], 4: []}
    seeds = range(8)
    for seed in seeds:
        rng = np.random.default_rng(seed)
        noisy = _noisy(_tests(), rng)
        for n_rec in (1, 4) if seed < 3 else (4,):
            result = identify(noisy[:n_rec], PlantParams(), FREE)
            e = result.estimates
            widths[n_rec].append([e[n].ci95[1] - e[n].ci95[0] for n in FREE])
            if n_rec == 4:
                for n in FREE:
                    lo, hi = e[n].ci95
                    covered[n] += lo <= getattr(TRUTH, n) <= hi
                    assert lo < e[n].value < hi
    # A 95 % interval misses 6 or more times in 8 with probability < 0.1 %.
    assert all(c >= 6 for c in covered.values()), covered
    assert np.all(np.median(widths[4], axis=0) < 0.7 * np.median(widths[1], axis=0))


def test_names_not_in_plantparams_are_skipped_with_a_note():
    free, skipped = free_parameters(['inertia', 'coulomb_friction_of_the_future'], PlantParams())
    assert [f.name for f in free] == ['inertia']
    assert 'coulomb_friction_of_the_future' in skipped
    result = identify(_tests(cases=CASES[:1]), PlantParams(), ['inertia', 'no_such_field'])
    assert set(result.estimates) == {'inertia'} and 'no_such_field' in result.skipped
    with pytest.raises(IdentificationError, match='nothing to identify'):
        identify(_tests(cases=CASES[:1]), PlantParams(), ['no_such_field'])


def test_bad_input_raises_identification_errors():
    with pytest.raises(IdentificationError, match='no recordings'):
        identify([], PlantParams(), FREE)
    with pytest.raises(IdentificationError, match='cannot be identified'):
        identify(_tests(cases=CASES[:1]), PlantParams(), ['rate_hz'])
    with pytest.raises(IdentificationError, match='sampled at 500 Hz'):
        t = StepTest.simulated(PlantParams(rate_hz=500.0), ControllerParams(rate_hz=500.0),
                               PAPER_GAINS['itae'], Scenario(horizon=0.1), 'slow')
        identify([t], PlantParams(), FREE)
    with pytest.raises(IdentificationError, match=r'r9: velocity has shape \(3,\)'):
        StepTest(np.zeros(3), np.zeros(3), np.zeros(3), (1, 1, 1, 1), CTRL,
                 Scenario(horizon=0.1), 'r9')


# -- bags and files ----------------------------------------------------------------------------

def _write_bag(path, plant=TRUTH, cases=CASES, controller=CTRL, with_controller=True,
               split=False):
    """Write simulated step tests as a tuner's bag (one rig, evaluations back to back)."""
    custom = bag.controller_custom_data(controller) if with_controller else {}
    start = 1_000_000_000
    with bag.BagWriter(path, custom_data={'producer': 'test', **custom}) as w:
        for i, (g, sp) in enumerate(cases):
            resp = simulate(plant, controller, [g], Scenario(setpoint=sp, horizon=0.6))
            rec = Recording.from_response(resp, 0, '/rig0', start)
            start = int(rec.stamps[-1]) + 5_000_000
            w.write_recording(rec)
            w.write_evaluation(Evaluation(0, i, tuple(g), 1.0, rig='/rig0',
                                          start_ns=int(rec.stamps[0]),
                                          end_ns=int(rec.stamps[-1]), samples=len(rec)))
            if split:  # one file per evaluation, as the tuner's one per generation
                w.split()
        w.write_evaluation(Evaluation(0, len(cases), (1.0, 1.0, 1.0, 1.0), 1e6,
                                      status='rejected', reason='test', rig='/rig0'))


@pytest.mark.parametrize('split', [False, True], ids=['one_file', 'split'])
def test_bag_reads_back_as_the_step_tests_that_made_it(tmp_path, split):
    ctrl = dataclasses.replace(CTRL, current_limit=400.0)
    _write_bag(tmp_path / 'bag', controller=ctrl, split=split)
    assert len(list((tmp_path / 'bag').glob('bag_*.mcap'))) == (len(CASES) + 1 if split else 1)
    tests, notes = bag.read_step_tests(tmp_path / 'bag')
    assert len(tests) == len(CASES) and [t.name for t in tests] == ['bag#0.0', 'bag#0.1',
                                                                    'bag#0.2', 'bag#0.3']
    assert any('1 evaluation(s) not valid' in n for n in notes)
    want = [StepTest.simulated(TRUTH, ctrl, g, Scenario(setpoint=sp, horizon=0.6))
            for g, sp in CASES]
    for t, w in zip(tests, want):
        assert t.controller == ctrl and t.scenario == w.scenario and t.gains == w.gains
        np.testing.assert_array_equal(t.voltage, w.voltage)
        np.testing.assert_array_equal(t.current, w.current)


def test_bag_without_controller_assumes_the_given_one(tmp_path):
    _write_bag(tmp_path / 'old', with_controller=False)
    tests, notes = bag.read_step_tests(tmp_path / 'old', CTRL)
    assert tests[0].controller == CTRL and any('no controller parameters' in n for n in notes)
    with pytest.raises(IdentificationError, match='not a rosbag2 directory'):
        bag.read_step_tests(tmp_path)


def test_a_damaged_piece_of_a_bag_is_left_out_of_the_step_tests(tmp_path):
    _write_bag(tmp_path / 'bag', split=True)
    piece = tmp_path / 'bag' / 'bag_1.mcap'
    os.truncate(piece, piece.stat().st_size // 2)
    lines = []
    tests, _ = bag.read_step_tests(tmp_path / 'bag', warn=lines.append)
    assert [t.name for t in tests] == ['bag#0.0', 'bag#0.2', 'bag#0.3']
    assert len(lines) == 1 and lines[0].startswith(f'{piece}: cannot be read (')
    for other in (tmp_path / 'bag').glob('bag_*.mcap'):
        other.unlink()
    with pytest.raises(IdentificationError, match=rf'no piece of the bag can be read: '
                       rf'{re.escape(str(tmp_path / "bag" / "bag_0.mcap"))}: missing; '):
        bag.read_step_tests(tmp_path / 'bag', warn=lines.append)


def test_cli_identifies_from_the_readable_pieces_and_names_the_skipped_one(tmp_path, capsys):
    _write_bag(tmp_path / 'bag', split=True)
    piece = tmp_path / 'bag' / 'bag_1.mcap'
    data = bytearray(piece.read_bytes())
    data[len(data) // 4:3 * len(data) // 4] = b'\xff' * (len(data) // 2)
    piece.write_bytes(bytes(data))
    out = tmp_path / 'out'
    rc = main(['identify', str(tmp_path / 'bag'), '--out', str(out), '--free', ','.join(FREE),
               '--quiet'])
    assert rc == 0
    err = capsys.readouterr().err
    assert f'dcmotor identify: warning: {piece}: cannot be read (' in err
    result = json.loads((out / 'identify.json').read_text())
    assert len(result['skipped_pieces']) == 1 and str(piece) in result['skipped_pieces'][0]
    assert [f['name'] for f in result['fit_percent']] == ['bag#0.0', 'bag#0.2', 'bag#0.3']
    for name in FREE:
        assert result['identified'][name] == pytest.approx(getattr(TRUTH, name), rel=1e-3,
                                                           abs=1e-6)


def test_cli_identifies_a_bag_and_writes_the_three_files(tmp_path, capsys):
    _write_bag(tmp_path / 'bag')
    # A dcmotor hil --gains --json file of the same rig; every 4th recording is held out.
    r = simulate(TRUTH, CTRL, [(8.0, 4.0, 2.0, 5.0)], Scenario(setpoint=25.0, horizon=0.6))
    doc = response_json(r, {}, dict(zip(('kp', 'ki', 'kd', 'wd'), (8.0, 4.0, 2.0, 5.0))))
    doc['controller'] = dataclasses.asdict(CTRL)
    (tmp_path / 'one.json').write_text(json.dumps(doc))
    out = tmp_path / 'out'
    rc = main(['identify', str(tmp_path / 'bag'), str(tmp_path / 'one.json'), '--out',
               str(out), '--json', str(tmp_path / 'copy.json'), '--free', ','.join(FREE),
               '--quiet'])
    assert rc == 0
    assert {p.name for p in out.iterdir()} == {'identified.yaml', 'identify.json',
                                               'identify.png'}
    assert (out / 'identify.png').read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    plant, _ = load_config([str(out / 'identified.yaml')])
    for name in FREE:
        assert getattr(plant, name) == pytest.approx(getattr(TRUTH, name), rel=1e-3, abs=1e-6)
    result = json.loads((out / 'identify.json').read_text())
    assert result == json.loads((tmp_path / 'copy.json').read_text())
    fits = result['fit_percent']
    assert [f['fitted'] for f in fits] == [True, True, True, True, False]
    assert [f['name'] for f in fits] == ['bag#0.0', 'bag#0.1', 'bag#0.2', 'one.json', 'bag#0.3']
    assert all(f['velocity'] > 99.9 and f['current'] > 99.9 for f in fits)
    assert set(result['identified']) == set(FREE) and result['skipped_pieces'] == []
    assert 'inertia' in capsys.readouterr().out


def test_cli_error_names_the_file(tmp_path, capsys):
    bad = tmp_path / 'bad.json'
    bad.write_text('{"t": [0, 0.001]}')
    assert main(['identify', str(bad), '--out', str(tmp_path / 'o'), '--quiet']) == 2
    assert str(bad) in capsys.readouterr().err
    assert main(['identify', str(tmp_path / 'none'), '--quiet']) == 2
    assert 'no such bag directory' in capsys.readouterr().err


def test_interval_ends_are_written_with_the_digits_that_tell_them_apart():
    assert interval_digits(2.91047, 2.91052) == ('2.91047', '2.91052')
    # A noiseless recording's narrow interval (the heavy rig's inertia): never "1 .. 1".
    lo, hi = interval_digits(1.0 - 3e-9, 1.0 + 3e-9, value=1.0)
    assert float(lo) < 1.0 < float(hi)
    assert interval_digits(0.0, 2.6e-4) == ('0', '0.00026')
    assert interval_digits(5.0, 5.0) == ('5', '5')  # a degenerate pair ends, at 15 digits
