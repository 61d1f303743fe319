# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Runs that end honestly: what ``dcmotor`` refuses before anything starts, and its exit codes.

Every refusal runs in this process through ``dcmotor``'s own ``main``: exit code 2, one line
naming the flag, no process started (none carries this process as its ``DCMOTOR_PARENT_PID``)
and no file written or changed in the test's directory.  Exit codes: 0 done, 1 the work failed,
2 bad input refused before anything starts (docs/cli.md).
"""

import argparse
import dataclasses
import errno
import json
import os
import re
import subprocess
import time

import numpy as np
import pytest
from test_faults_processes import children

from dcmotor_ros import cli
from dcmotor_ros.commands import hil, tune
from dcmotor_ros.commands.simulate import response_json
from dcmotor_ros.core import config as cfg
from dcmotor_ros.core import ga
from dcmotor_ros.core.simulate import Scenario, simulate
from dcmotor_ros.hil import settings as st

GAINS = ['--gains', '9.917', '7.689', '3.804', '2.019']


def hil_checkpoint(path, **settings) -> None:
    """Write a ga_tuner checkpoint of one scored generation with these settings."""
    s = dataclasses.replace(st.TunerSettings(), **settings)
    bounds = np.array([b[1:] for b in s.bounds])
    run = ga.GA(bounds[:, 0], bounds[:, 1], ga.make_config(
        s.profile, population=s.population_size, max_generations=s.max_generations),
        np.random.default_rng(0))
    X = run.ask()
    run.tell(np.arange(X.shape[0], dtype=float))
    os.makedirs(os.path.dirname(path), exist_ok=True)
    run.save(path, {'command': 'ga_tuner', 'settings': s.to_dict(),
                    'plant': dataclasses.asdict(cfg.PlantParams()),
                    'controller': dataclasses.asdict(cfg.ControllerParams())})


@pytest.fixture
def place(tmp_path):
    """Make a file, an earlier run's directory, checkpoints of a hil and a calibrated run."""
    (tmp_path / 'file').write_text('not a directory\n')
    (tmp_path / 'earlier').mkdir()
    (tmp_path / 'earlier' / 'results.json').write_text('{}\n')
    hil_checkpoint(str(tmp_path / 'C' / 'checkpoint.json'), population_size=4,
                   max_generations=2)
    hil_checkpoint(str(tmp_path / 'K' / 'checkpoint.json'), mode='calibrated')
    return tmp_path


def tree(root) -> dict:
    """Return ``{path: (size, mtime)}`` of every file and the set of directories under root."""
    files, dirs = {}, set()
    for base, subdirs, names in os.walk(root):
        dirs.update(os.path.join(base, d) for d in subdirs)
        for n in names:
            st_ = os.stat(os.path.join(base, n))
            files[os.path.join(base, n)] = (st_.st_size, st_.st_mtime_ns)
    return {'files': files, 'dirs': dirs}


def refused(argv, place, capsys) -> str:
    """Run ``dcmotor ARGV`` (P: the test's directory); return its one line after checks."""
    argv = [a.replace('P/', f'{place}/') for a in argv]
    before = tree(place)
    try:
        code = cli.main(argv)
    except SystemExit as exc:  # argparse's refusals
        code = exc.code
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1, err
    assert tree(place) == before  # nothing written, no directory made
    assert not children(os.getpid())
    return err.replace(f'{place}/', 'P/')


#: (arguments, the one line). P/ is the test's directory.
REFUSALS = [
    # A namespace that is not a ROS name, or one given twice (no node started).
    (['bringup', '--ns', 'a b'],
     r"dcmotor bringup: error: --ns 'a b': not a valid ROS namespace \('/a b'\): namespace "
     r"must not contain characters other than alphanumerics, '_', or '/'"),
    (['bringup', '--ns', '1rig'],
     r"dcmotor bringup: error: --ns '1rig': not a valid ROS namespace \('/1rig'\): namespace "
     r'must not have a token that starts with a number'),
    (['bringup', '--ns', 'rig0', '--ns', '/rig0/'],
     r"dcmotor bringup: error: --ns '/rig0/': the namespace /rig0 is given twice \(as 'rig0' "
     r'before\): one rig per namespace'),
    # Output paths a command could not write, refused before its work.
    (['hil', '--out', 'P/file'], r'dcmotor hil: error: --out: P/file exists and is not a '
     r'directory'),
    (['tune', '--out', 'P/file/run', '--population', '4', '--generations', '1'],
     r'dcmotor tune: error: --out: P/file/run: P/file is not a directory'),
    (['reproduce', '--out', '/proc/dcmotor_run'],
     r'dcmotor reproduce: error: --out: /proc/dcmotor_run: cannot write in /proc \(.+\)'),
    (['identify', 'P/none.json', '--out', 'P/file'],
     r'dcmotor identify: error: --out: P/file exists and is not a directory'),
    (['hil', *GAINS, '--json', '/proc/dcmotor/r.json', '--out', 'P/one'],
     r'dcmotor hil: error: --json: /proc/dcmotor/r.json: cannot write in /proc \(.+\)'),
    (['tune', '--json', 'P/file/r.json'],
     r'dcmotor tune: error: --json: P/file/r.json: P/file is not a directory'),
    (['tune', '--checkpoint', 'P/earlier'], r'dcmotor tune: error: --checkpoint: P/earlier is '
     r'a directory'),
    (['identify', 'P/none.json', '--json', 'P/file/i.json', '--out', 'P/new'],
     r'dcmotor identify: error: --json: P/file/i.json: P/file is not a directory'),
    (['reproduce', '--out', 'P/new', '--json', 'P/file/d.json'],
     r'dcmotor reproduce: error: --json: P/file/d.json: P/file is not a directory'),
    (['simulate', '--plot', 'P/file/x.png'],
     r'dcmotor simulate: error: --plot: P/file/x.png: P/file is not a directory'),
    # An --out that holds an earlier run's results.
    *[([cmd, *pre, '--out', 'P/earlier'],
       rf'dcmotor {cmd}: error: --out: P/earlier holds the results of an earlier run '
       r'\(results.json\): give another directory, or --overwrite')
      for cmd, pre in (('hil', []), ('hil', GAINS), ('tune', []), ('reproduce', []),
                       ('identify', ['P/none.json']))],
    (['hil', '--resume', 'P/C/checkpoint.json', '--out', 'P/earlier'],
     r'dcmotor hil: error: --out: P/earlier holds the results of an earlier run'
     r' \(results.json\): give another directory, or --overwrite'),
    # hil --resume: flags that contradict the checkpoint, a calibrated run's checkpoint.
    (['hil', '--resume', 'P/C/checkpoint.json', '--mode', 'hybrid', '--population', '7',
      '--generations', '9'],
     r"dcmotor hil: error: --mode: the checkpoint was started with 'hil'; --resume continues "
     r'that run as it was, so drop --mode or start a new run'),
    (['hil', '--resume', 'P/C/checkpoint.json', '--population-size', '7'],
     r'dcmotor hil: error: --population-size: the checkpoint was started with 4; .*'),
    (['hil', '--resume', 'P/C/checkpoint.json', '--generations', '9'],
     r'dcmotor hil: error: --generations: the checkpoint was started with 2; .*'),
    (['hil', '--resume', 'P/C/checkpoint.json', '--bounds', 'kp=0:20'],
     r"dcmotor hil: error: --bounds: the checkpoint was started with \{'kp': \[0.0, 10.0\], "
     r'.*'),
    (['hil', '--resume', 'P/K/checkpoint.json'],
     r'dcmotor hil: error: P/K/checkpoint.json: a calibrated run cannot be resumed \(its '
     r'identification recordings are not in the checkpoint\): start it again without '
     r'--resume'),
    # hil --gains: the flags of a GA run have no use.
    (['hil', *GAINS, '--mode', 'calibrated'],
     r'dcmotor hil: error: --mode: no use with --gains \(one live evaluation on one rig, no '
     r'GA\): drop it, or drop --gains'),
    (['hil', *GAINS, '--rigs', '2', '--population', '8', '--apply-best'],
     r'dcmotor hil: error: --rigs, --population, --apply-best: no use with --gains \(.*\): '
     r'drop them, or drop --gains'),
    (['hil', *GAINS, '--resume', 'P/C/checkpoint.json'],
     r'dcmotor hil: error: --resume: no use with --gains .*'),
    # A bad setting of the ga_tuner is refused here, before --out is made.
    (['hil', '--fitness', 'bogus', '--out', 'P/new'],
     r"dcmotor hil: error: .*unknown metric 'bogus'.*"),
    (['hil', *GAINS, '--fitness', 'bogus', '--out', 'P/new'],
     r"dcmotor hil: error: .*unknown metric 'bogus'.*"),
]


@pytest.mark.parametrize('argv, message', REFUSALS, ids=[' '.join(a) for a, _ in REFUSALS])
def test_refused_with_code_2_in_one_line_before_anything_starts(argv, message, place, capsys,
                                                                monkeypatch):
    monkeypatch.chdir(place)  # a default --out (hil_results, identify_results) lands there
    assert re.fullmatch(message, refused(argv, place, capsys))


def test_an_immutable_directory_is_refused_though_root_may_write_anywhere(place, capsys):
    locked = place / 'locked'
    locked.mkdir()
    if subprocess.run(['chattr', '+i', str(locked)], capture_output=True).returncode:
        pytest.skip('chattr +i is not available here')
    try:
        for argv in (['tune', '--out', 'P/locked/run'],
                     ['hil', *GAINS, '--json', 'P/locked/r.json', '--out', 'P/o']):
            line = refused(argv, place, capsys)
            assert re.fullmatch(r'dcmotor \w+: error: --(out|json): P/locked/\S+: cannot write '
                                r'in P/locked \(Operation not permitted\)', line), line
    finally:
        subprocess.run(['chattr', '-i', str(locked)], check=True)


@pytest.fixture
def hil_runs(monkeypatch):
    """Replace hil's runs by a record of what they would run (no process is started)."""
    runs = []
    monkeypatch.setattr(hil, '_tune', lambda args, values, env, where:
                        runs.append((args, values)) or 0)
    monkeypatch.setattr(hil, '_single', lambda args, env, where: runs.append((args, None)) or 0)
    return runs


def test_hil_resume_runs_the_checkpoints_settings_in_its_directory(place, hil_runs):
    assert cli.main(['hil', '--resume', str(place / 'C' / 'checkpoint.json')]) == 0
    (args, values), = hil_runs
    assert (values['mode'], values['population_size'], values['max_generations']) == \
        ('hil', 4, 2)
    assert (args.mode, args.population, args.generations) == ('hil', 4, 2)  # what it prints
    assert args.out == str(place / 'C')  # the checkpoint's own directory: not refused
    # A flag that agrees with the checkpoint is no contradiction.
    assert cli.main(['hil', '--resume', str(place / 'C' / 'checkpoint.json'),
                     '--population-size', '4', '--out', str(place / 'C')]) == 0


def test_overwrite_lets_a_run_into_an_earlier_runs_directory(place, hil_runs):
    assert cli.main(['hil', '--out', str(place / 'earlier'), '--overwrite']) == 0
    assert cli.main(['hil', *GAINS, '--out', str(place / 'earlier'), '--overwrite']) == 0
    assert len(hil_runs) == 2


def test_tune_refuses_its_own_earlier_run_unless_resumed_or_overwritten(tmp_path, capsys):
    small = ['tune', '--population', '4', '--generations', '2', '--horizon', '0.2', '--quiet']
    out = tmp_path / 'run'
    assert cli.main([*small, '--out', str(out)]) == 0
    first = (out / 'result.json').read_text()
    line = refused([*small, '--seed', '3', '--out', str(out)], tmp_path, capsys)
    assert line == ('dcmotor tune: error: --out: P/run holds the results of an earlier run '
                    '(result.json, checkpoint.json): give another directory, or --overwrite')
    assert (out / 'result.json').read_text() == first
    assert cli.main(['tune', '--resume', str(out / 'checkpoint.json'), '--out', str(out),
                     '--quiet']) == 0
    assert cli.main([*small, '--seed', '3', '--out', str(out), '--overwrite']) == 0
    assert json.loads((out / 'result.json').read_text())['seed'] == 3


def test_identify_of_recordings_that_cannot_be_fitted_is_refused_before_the_fit(tmp_path,
                                                                                capsys):
    # A recording of a controller at 500 Hz for the 1 kHz plant: the recordings do not fit the
    # plant they are to identify, which is bad input, refused before the fit (a fit that runs
    # and determines nothing is the failure of the work: test_identify_rigs.py).
    ctrl = cfg.ControllerParams()
    r = simulate(cfg.PlantParams(), ctrl, [ctrl.gains], Scenario(setpoint=25.0, horizon=0.3))
    doc = response_json(r, {}, dict(zip(('kp', 'ki', 'kd', 'wd'), ctrl.gains)))
    doc['controller'] = dataclasses.asdict(cfg.replace(ctrl, rate_hz=500.0))
    (tmp_path / 'slow.json').write_text(json.dumps(doc))
    out = tmp_path / 'out'
    assert cli.main(['identify', str(tmp_path / 'slow.json'), '--out', str(out),
                     '--quiet']) == 2
    err = capsys.readouterr().err.strip()
    assert err == 'dcmotor identify: error: slow.json: sampled at 500 Hz, the plant at 1000 Hz'
    assert not out.exists()
    # What the fit is given is refused before it starts.
    assert cli.main(['identify', str(tmp_path / 'slow.json'), '--free', 'rate_hz', '--out',
                     str(out), '--quiet']) == 2
    assert capsys.readouterr().err.strip().startswith('dcmotor identify: error: --free: '
                                                      'rate_hz: cannot be identified')


def test_a_write_that_fails_after_the_checks_is_a_failed_work(tmp_path, capsys, monkeypatch):
    def full(path, doc):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    monkeypatch.setattr(tune, 'write_json', full)
    assert cli.main(['tune', '--population', '4', '--generations', '1', '--horizon', '0.2',
                     '--quiet', '--json', str(tmp_path / 'r.json')]) == 1
    err = capsys.readouterr().err.strip()
    assert err == f"dcmotor tune: error: [Errno 28] No space left on device: '{tmp_path}/r.json'"


@pytest.mark.parametrize('tuner, code', [(0, 0), (1, 1), (2, 1), (-9, 1), (130, 130)])
def test_hil_exit_code_of_its_tuner(tuner, code):
    # The tuner's 2 (a setting it refused) comes after the rigs started: a failed work.
    assert hil._work_code(tuner) == code


def test_the_last_line_of_an_interrupted_run_names_what_can_be_resumed(tmp_path):
    out = tmp_path / 'run'
    out.mkdir()
    started = time.time()

    def said(mode='hil', resume=None):
        return hil._resumable(argparse.Namespace(mode=mode, out=str(out), resume=resume),
                              started)

    assert said() == 'no generation was completed, so there is no checkpoint: nothing to resume'
    assert said('calibrated') == ('a calibrated run cannot be resumed (its identification '
                                  'recordings are in no checkpoint): nothing to continue, start '
                                  'it again')
    assert said(resume='old/checkpoint.json') == (
        'no generation completed since old/checkpoint.json: continue from it again with '
        '--resume old/checkpoint.json')
    ck = out / 'checkpoint.json'
    ck.write_text('{}')
    os.utime(ck, (started - 60, started - 60))  # an earlier run's (--overwrite)
    assert said().startswith('no generation was completed')
    os.utime(ck, (started + 1, started + 1))  # this run's
    assert said() == (f'{ck} holds the last complete generation: continue with --resume {ck}')
    assert said('calibrated').startswith('a calibrated run cannot be resumed')
