# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""``dcmotor tune``: outputs, JSON fields, parameter file, progress modes, resume, errors."""

import json
import re
import sys

import numpy as np
import pytest
from pngs import assert_png, BODE, RESPONSE, WIDE

from dcmotor_ros.cli import main
from dcmotor_ros.core import config, ga
from dcmotor_ros.core.margins import margins

SMALL = ['--population', '8', '--generations', '4']
JSON_FIELDS = {'gains', 'cost', 'objective', 'profile', 'seed', 'generations', 'polish_steps',
               'evaluations', 'stop_reason', 'stop_message', 'wall_time_s', 'metrics',
               'bound_flags', 'variant_costs', 'margins', 'settings', 'history'}


def tune(*argv):
    """Run ``dcmotor tune``; return its exit code (argparse errors included)."""
    try:
        return main(['tune', *argv])
    except SystemExit as exc:
        return exc.code


def test_small_run_writes_every_output(tmp_path, capsys):
    out = tmp_path / 'out'
    assert tune(*SMALL, '--quiet', '--out', str(out), '--json', str(tmp_path / 'r.json')) == 0
    stdout, stderr = capsys.readouterr()
    assert stderr == ''
    doc = json.loads((tmp_path / 'r.json').read_text())
    assert set(doc) == JSON_FIELDS
    assert doc['evaluations'] <= 32 and doc['profile'] == 'default' and doc['seed'] == 0
    assert set(doc['gains']) == {'kp', 'ki', 'kd', 'wd'}
    assert set(doc['history'][0]) == {'generation', 'phase', 'evaluations', 'best', 'mean',
                                      'time'}
    assert doc['cost'] == doc['history'][-1]['best']
    for name in ('pid_controller.yaml', 'result.json', 'checkpoint.json'):
        assert (out / name).stat().st_size > 0
    assert_png(out / 'response.png', RESPONSE)
    assert_png(out / 'convergence.png', WIDE)
    assert_png(out / 'margins.png', BODE)
    g = doc['gains']
    assert f'kp={g["kp"]:.6g}' in stdout and 'stopped' in stdout and 'rise_time' in stdout
    # The parameter file is a valid pid_controller file holding the tuned gains.
    params = config.read_params_file(out / 'pid_controller.yaml', 'pid_controller',
                                     (config.ControllerParams, config.ControllerNodeParams))
    ctrl = config.from_mapping(config.ControllerParams, params)
    assert ctrl.gains == tuple(g[k] for k in ('kp', 'ki', 'kd', 'wd'))
    assert ctrl.current_kp == config.ControllerParams().current_kp


def test_result_flags_genes_on_bounds_in_plain_words(capsys):
    assert tune('--population', '20', '--generations', '40', '--quiet') == 0
    stdout = capsys.readouterr().out
    assert "note: kp is at its upper bound 10: the optimum may lie outside the paper's range; " \
        'widen --bounds' in stdout


def test_progress_is_one_line_per_generation_off_a_terminal(tmp_path, capsys):
    assert tune(*SMALL, '--json', str(tmp_path / 'r.json')) == 0
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith('tune: gen')]
    history = json.loads((tmp_path / 'r.json').read_text())['history']
    assert len(lines) == len(history) >= 3
    assert all(f'evals {h["evaluations"]:6d} best {h["best"]:.6g}' in ln
               for ln, h in zip(lines, history))


def test_progress_is_a_bar_on_a_terminal(capsys, monkeypatch):
    monkeypatch.setattr(sys.stderr, 'isatty', lambda: True, raising=False)
    assert tune(*SMALL) == 0
    err = capsys.readouterr().err
    assert 'tune: gen' not in err
    # One bar redrawn in place (carriage returns), full at the end: 32 of 32 evaluations.
    frames = [f for f in err.split('\r') if f.strip()]
    assert len(frames) >= 3 and '32/32' in frames[-1], frames


def test_quiet_prints_no_progress(capsys):
    assert tune(*SMALL, '--quiet') == 0
    assert capsys.readouterr().err == ''


def test_composite_objective_constraint_load_step_and_variants(tmp_path, capsys):
    path = tmp_path / 'r.json'
    assert tune(*SMALL, '--quiet', '--fitness', 'itae+10*overshoot', '--max-overshoot', '5',
                '--load-torque', '100', '--vary', 'inertia=+-20%', '--aggregate', 'mean',
                '--json', str(path)) == 0
    doc = json.loads(path.read_text())
    assert doc['objective'] == 'itae+10*overshoot s.t. overshoot<=5'
    assert len(doc['variant_costs']) == 3
    assert doc['cost'] == pytest.approx(np.mean(doc['variant_costs']))
    assert 'load torque 100 N m at 1 s' in capsys.readouterr().out


@pytest.mark.parametrize('argv,match', [
    (['--fitness', 'bogus'], "unknown metric 'bogus'"),
    (['--bounds', 'kp=5:1'], 'LOW < HIGH'),
    (['--vary', 'mass=1'], 'NAME one of'),
    (['--population', '2'], 'must be >= 4'),
    (['--setpoint', '0'], 'non-zero'),
    (['--load-time', '5'], 'inside the horizon'),
    (['--constraint', 'overshoot>5'], 'METRIC<=LIMIT'),
])
def test_bad_values_are_one_line_and_exit_2(argv, match, capsys):
    assert tune(*argv, '--quiet') == 2
    err = capsys.readouterr().err.strip()
    assert match in err and len(err.splitlines()) == 1


def test_resume_continues_to_the_uninterrupted_result(tmp_path, monkeypatch, capsys):
    argv = ['--population', '10', '--generations', '8', '--profile', 'matlab', '--quiet']
    assert tune(*argv, '--json', str(tmp_path / 'full.json')) == 0
    ck = tmp_path / 'ck.json'
    real_tell = ga.GA.tell

    def crashing_tell(self, cost):
        if self.generation == 4:
            raise KeyboardInterrupt
        return real_tell(self, cost)

    monkeypatch.setattr(ga.GA, 'tell', crashing_tell)
    assert tune(*argv, '--checkpoint', str(ck)) == 130
    monkeypatch.setattr(ga.GA, 'tell', real_tell)
    assert tune('--resume', str(ck), '--quiet', '--json', str(tmp_path / 'resumed.json')) == 0
    full = json.loads((tmp_path / 'full.json').read_text())
    resumed = json.loads((tmp_path / 'resumed.json').read_text())
    for key in ('gains', 'cost', 'generations', 'evaluations', 'stop_reason', 'settings'):
        assert resumed[key] == full[key], key
    assert [h['best'] for h in resumed['history']] == [h['best'] for h in full['history']]
    capsys.readouterr()
    # A flag that contradicts the checkpoint is refused; a damaged checkpoint too.
    assert tune('--resume', str(ck), '--seed', '3') == 2
    assert '--seed: the checkpoint was started with 0' in capsys.readouterr().err
    ck.write_text(ck.read_text()[:100])
    assert tune('--resume', str(ck)) == 2
    assert 'corrupted' in capsys.readouterr().err


def test_matlab_profile_reports_its_generations(tmp_path):
    path = tmp_path / 'r.json'
    assert tune('--profile', 'matlab', '--population', '10', '--generations', '3', '--quiet',
                '--json', str(path)) == 0
    doc = json.loads(path.read_text())
    assert doc['generations'] == 3 and doc['evaluations'] == 10 + 3 * 9
    assert doc['stop_reason'] == 'max_generations' and doc['polish_steps'] == 0


def _margins_of(doc, plant=None):
    gains = {k: doc['gains'][k] for k in ('kp', 'ki', 'kd', 'wd')}
    ctrl = config.replace(config.ControllerParams(), **gains)
    return margins(plant or config.PlantParams(), ctrl).as_dict()


def test_result_holds_the_margins_of_the_best_gains_on_the_config(tmp_path, capsys):
    rig = tmp_path / 'rig.yaml'
    rig.write_text("motor_sim:\n  ros__parameters:\n    command_delay: 2\n    inertia: 2.5\n")
    assert tune(*SMALL, '--quiet', '--config', str(rig), '--json', str(tmp_path / 'r.json')) == 0
    doc = json.loads((tmp_path / 'r.json').read_text())
    want = _margins_of(doc, config.PlantParams(command_delay=2, inertia=2.5))
    assert list(doc['margins']) == list(want)
    for key, value in want.items():
        if value is None or not np.isfinite(value):
            assert doc['margins'][key] is None, key
        else:
            assert doc['margins'][key] == pytest.approx(value, rel=1e-12, abs=1e-15), key
    assert 'phase_margin_deg' in capsys.readouterr().out


# Measured: with this budget the unconstrained best has a phase margin of 65.0 deg (seed 0);
# 75 deg is above it, so the constraint must move the result.
BUDGET = ['--population', '12', '--generations', '15', '--quiet']


def test_min_phase_margin_moves_the_best_gains_above_it(tmp_path):
    assert tune(*BUDGET, '--json', str(tmp_path / 'free.json')) == 0
    free = json.loads((tmp_path / 'free.json').read_text())
    assert free['margins']['phase_margin_deg'] < 75.0
    assert tune(*BUDGET, '--min-phase-margin', '75', '--json', str(tmp_path / 'pm.json')) == 0
    held = json.loads((tmp_path / 'pm.json').read_text())
    assert held['settings']['min_phase_margin'] == 75.0
    assert held['margins']['phase_margin_deg'] >= 75.0
    assert _margins_of(held)['phase_margin_deg'] >= 75.0
    assert held['cost'] < 1e6  # feasible: not a penalty
    assert held['cost'] > free['cost']  # the constraint costs ITAE


@pytest.mark.parametrize('value, match', [
    ('-1', r'--min-phase-margin: must be a finite number >= 0 and < 180 deg'),
    ('180', r'--min-phase-margin: must be a finite number >= 0 and < 180 deg'),
    ('nan', r'argument --min-phase-margin: must be finite'),
    ('inf', r'argument --min-phase-margin: must be finite'),
])
def test_bad_min_phase_margin_is_refused_before_any_work(tmp_path, value, match, capsys):
    out = tmp_path / 'out'
    assert tune('--min-phase-margin', value, '--out', str(out)) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
    assert re.search(match, err), err
    assert not out.exists()
