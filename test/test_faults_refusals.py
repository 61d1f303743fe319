# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Early, clear refusals: one line, exit code 2, before any process starts.

Each line names the value and the rule it breaks.
Each command runs in this process through ``dcmotor``'s own ``main`` (the code path of the
console script); "no process started" is checked twice: ``--out`` was never created (the
command creates it before it starts anything) and no process carries this process as its
``DCMOTOR_PARENT_PID``.  One refusal also runs as a real ``dcmotor`` process for its exit code.
"""

import os
import re
import signal
import subprocess
import sys

import numpy as np
import pytest
from dcmotor_ros.testing.nodes import wait_until
from test_faults_processes import assert_none_left, children, dcmotor

from dcmotor_ros import cli
from dcmotor_ros.commands import _args
from dcmotor_ros.core.config import ControllerParams, PlantParams
from dcmotor_ros.core.objective import Objective, PENALTY
from dcmotor_ros.core.simulate import Scenario, simulate

#: The checkout under test (its config/, launch/, setup.py and package.xml).
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

#: (arguments, what the one line must say).
REFUSALS = [
    (['simulate', '--horizon', '1e9'],
     r"--horizon 1e\+09 s: needs [\d.]+ TiB \(12 arrays of 1 x 1000000000001 samples of 8 "
     r'bytes\), more than the [\d.]+ \w+ of memory available'),
    (['tune', '--population', '100000', '--horizon', '100'],
     r'--population 100000 with --horizon 100 s: needs [\d.]+ GiB .* of memory available'),
    (['hil', '--horizon', '1e7'],
     r'--horizon 1e\+07 s with --population 10: needs [\d.]+ \w+ .* of memory available'),
    (['hil', '--domain-id', '999'],
     r"argument --domain-id: must be >= 0 and <= 232, got '999'"),
    (['hil', '--gains', 'nan', '1', '1', '1'], r"argument --gains: must be finite, got 'nan'"),
    (['hil', '--gains', '1', '1', '1', '0'],
     r'--gains: wd: must be a finite number >= 0\.001 and <= 1e\+06, got 0\.0'),
    (['hil', '--gains', '1', '-2', '1', '1'],
     r'--gains: ki: must be a finite number >= 0 and <= 100000, got -2\.0'),
    (['hil', '--resume', 'RUN/absent.json'],
     r'RUN/absent.json: cannot read the checkpoint: No such file or directory'),
    (['hil', '--resume', 'RUN/bad.json'],
     r'RUN/bad.json: the checkpoint is corrupted \(not valid JSON: .*\)'),
    (['hil', '--resume', 'RUN/tune.json'], r'RUN/tune.json: not a checkpoint of the ga_tuner'),
]


@pytest.fixture
def files(tmp_path):
    """Make a directory with a file that is not JSON and a checkpoint of dcmotor tune."""
    (tmp_path / 'bad.json').write_text('{not json')
    assert cli.main(['tune', '--population', '4', '--generations', '1', '--horizon', '0.1',
                     '--checkpoint', str(tmp_path / 'tune.json'), '--quiet']) == 0
    return tmp_path


@pytest.mark.parametrize('argv, message', REFUSALS, ids=[' '.join(a) for a, _ in REFUSALS])
def test_refused_in_one_line_with_code_2_before_anything_starts(argv, message, files, capsys):
    out = files / 'out'
    argv = [a.replace('RUN', str(files)) for a in argv]
    if argv[0] == 'hil':
        argv += ['--out', str(out)]
    try:
        code = cli.main(argv)
    except SystemExit as exc:  # argparse's refusals
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1, err
    assert re.fullmatch(rf'dcmotor {argv[0]}: error: {message.replace("RUN", str(files))}',
                        err.strip()), err
    assert not out.exists()
    assert not children(os.getpid())


def test_a_refusal_is_exit_code_2_of_the_dcmotor_process(tmp_path):
    out = tmp_path / 'out'
    proc = subprocess.run([sys.executable, '-m', 'dcmotor_ros.cli', 'hil', '--gains', '1', '1',
                           '1', '0', '--out', str(out)], cwd=REPO, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip() == ('dcmotor hil: error: --gains: wd: must be a finite number '
                                   '>= 0.001 and <= 1e+06, got 0.0') and not proc.stdout
    assert not out.exists()


def test_memory_bound_is_the_arrays_of_the_simulation():
    assert _args.size_text(7.28 * 2 ** 40) == '7.28 TiB'
    _args.check_memory('x', 1, 1000, available=12 * 8 * 1000)  # fits exactly
    with pytest.raises(_args.UsageError, match=r'^x: needs 93.8 KiB \(12 arrays of 1 x 1000 '
                       r'samples of 8 bytes\), more than the 93.7 KiB of memory available$'):
        _args.check_memory('x', 1, 1000, available=12 * 8 * 1000 - 100)


def test_a_penalized_cost_says_why():
    # These gains (itae 0.69, cost 1e+09) give a limit cycle of the saturated loop.
    objective = Objective.parse('itae')
    gains = np.array([[1e6, 100, 10, 50], [9.917, 7.689, 3.804, 2.019]])
    resp = simulate(PlantParams(), ControllerParams(), gains, Scenario(horizon=1.0))
    costs = objective.score_response(resp)
    assert costs[0] == PENALTY and costs[1] < PENALTY
    reasons = objective.penalty_reasons(resp.t, resp.velocity, resp.reference, resp.voltage)
    assert reasons == ['oscillates without decaying after t = 0 s', '']
    # Beyond divergence_limit x the setpoint: the first such sample is named.
    y = resp.velocity[1].copy()
    y[312:] = 6 * resp.reference[1, -1]
    assert objective.penalty_reasons(resp.t, y, resp.reference[1]) == [
        'diverged at t = 0.312 s']
    nan = objective.penalty_reasons(resp.t, np.full((1, resp.t.size), np.nan),
                                    resp.reference[1:])
    assert nan == ['diverged at t = 0 s']


@pytest.mark.ros
def test_dcmotor_hil_gains_says_why_its_cost_is_penalized(tmp_path):
    # A penalized cost (`cost itae 1e+09` beside `itae 0.689985`) comes with its reason.
    # (kp = 1e4, at the schema's bound, gives the limit cycle.)
    proc = dcmotor('hil', '--gains', '1e4', '100', '10', '50', '--horizon', '1', '--out',
                   str(tmp_path / 'run'))
    try:
        assert proc.wait_exit(timeout=240) == 0, proc.output()
        text = proc.output()
        assert re.search(r'cost itae +1e\+09 \(penalized: oscillates without decaying after '
                         r't = 0 s\) \(model: 1e\+09 \(penalized: oscillates', text), text
        assert_none_left(proc.proc.pid)
    finally:
        proc.close()


@pytest.mark.ros
@pytest.mark.slow
def test_an_interrupted_calibrated_run_says_that_nothing_can_be_resumed(tmp_path):
    # Its last line said to continue with --resume DIR/checkpoint.json: there was no checkpoint,
    # and a calibrated run cannot be resumed.
    out = tmp_path / 'run'
    proc = dcmotor('hil', '--mode', 'calibrated', '--horizon', '0.3', '--out', str(out))
    try:
        log = out / 'logs' / 'ga_tuner.log'
        wait_until(lambda: log.is_file() and 'identification experiments' in log.read_text(),
                   180, 'the identification experiments of round 0', alive=proc)
        assert proc.stop(signal.SIGINT, timeout=90) == 130, proc.output()
        assert_none_left(proc.proc.pid)
        last = proc.output().strip().splitlines()[-1]
        assert re.fullmatch(r'dcmotor hil: interrupted by SIGINT after \d+ s; (the bag is '
                            r'closed; )?a calibrated run cannot be resumed \(its identification '
                            r'recordings are in no checkpoint\): nothing to continue, start it '
                            r'again', last), proc.output()
        assert not (out / 'results.json').exists()
    finally:
        proc.close()
