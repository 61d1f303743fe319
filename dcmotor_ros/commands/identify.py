# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
``dcmotor identify``: fit the drive's parameters to recorded step responses.

Reads the tuner's bags (every valid evaluation) and ``dcmotor hil --gains --json`` files, fits
the plant by simulation error (:mod:`dcmotor_ros.core.identify`), holds every K-th recording
out to validate on, and writes to ``--out``: ``identified.yaml`` (a motor_sim parameter file,
for ``dcmotor simulate --config``), ``identify.json`` and ``identify.png``.

Flags, output paths and the recordings are checked before the fit (exit code 2 for one that
is refused); a fit that cannot be made is a failure of the work (exit code 1).  A bag piece
that cannot be read is named in a warning (and in ``identify.json``) and the fit uses the rest.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys

import numpy as np

from dcmotor_ros.commands._args import add_overwrite_argument, check_outputs, UsageError
from dcmotor_ros.commands.simulate import add_config_argument, load_config
from dcmotor_ros.core import config as cfg
from dcmotor_ros.core import identify as ident
from dcmotor_ros.core.errors import IdentificationError
from dcmotor_ros.core.simulate import Scenario
from dcmotor_ros.hil.bag import read_step_tests
from dcmotor_ros.outputs.files import write_json

HELP = 'Identify the drive\'s parameters from recorded step responses (bags or hil --json).'


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Declare the flags of ``dcmotor identify``."""
    parser.add_argument('inputs', nargs='+', metavar='BAG',
                        help='tuner bag directories and/or dcmotor hil --gains --json files')
    parser.add_argument('--out', default='identify_results', metavar='DIR',
                        help='write identified.yaml, identify.json, identify.png there '
                        '(default: identify_results)')
    parser.add_argument('--json', metavar='FILE', help='also write identify.json to FILE')
    add_overwrite_argument(parser)
    parser.add_argument('--free', default=','.join(ident.DEFAULT_FREE), metavar='NAMES',
                        help='comma-separated PlantParams fields to fit (default: '
                        f'{",".join(ident.DEFAULT_FREE)}; names not in this version are '
                        'skipped)')
    parser.add_argument('--validate-every', type=int, default=4, metavar='K',
                        help='hold recordings K, 2K, ... out of the fit and validate on them '
                        '(default: 4; 0: fit all)')
    parser.add_argument('--max-nfev', type=int, default=200, metavar='N',
                        help='simulations allowed per fit (default: 200)')
    add_config_argument(parser)
    parser.add_argument('--quiet', action='store_true', help='no progress output')


def read_json(path: str, controller: cfg.ControllerParams) -> ident.StepTest:
    """
    Read a ``dcmotor hil --gains --json`` (or ``dcmotor simulate --json``) file as a step test.

    The file's ``controller`` entry, when present, is the controller it ran; else
    ``controller`` is assumed.

    Raises
    ------
    IdentificationError
        Naming the file when it is not of that form.

    """
    try:
        with open(path, encoding='utf-8') as fh:
            doc = json.load(fh)
        gains = doc['gains']
        if not gains:
            raise IdentificationError(f'{path}: an open-loop response (no gains) cannot be '
                                      'identified from')
        if 'controller' in doc:
            controller = cfg.from_mapping(cfg.ControllerParams, doc['controller'], path)
        arrays = {k: np.asarray(doc[k], dtype=float) for k in
                  ('t', 'velocity', 'current', 'voltage', 'setpoint')}
        g = [float(gains[k]) for k in ('kp', 'ki', 'kd', 'wd')]
    except OSError as exc:
        raise IdentificationError(f'{path}: cannot read: {exc.strerror}') from None
    except (ValueError, KeyError, TypeError) as exc:
        raise IdentificationError(f'{path}: not a dcmotor hil --gains --json file ({exc!r})'
                                  ) from None
    sp = arrays['setpoint']
    final = float(sp[-1])
    on = np.flatnonzero(sp != final)
    k0 = int(on[-1]) + 1 if on.size else 0
    if final == 0.0 or np.any(sp[:k0] != 0.0):
        raise IdentificationError(f'{path}: the setpoint is not one step from 0')
    scenario = Scenario(setpoint=final, horizon=(sp.size - 1) * controller.dt,
                        setpoint_time=k0 * controller.dt)
    return ident.StepTest(arrays['velocity'], arrays['current'], arrays['voltage'], tuple(g),
                          controller, scenario, os.path.basename(path))


def _read(paths: list[str], controller: cfg.ControllerParams, log,
          warn) -> list[ident.StepTest]:
    tests = []
    for path in paths:
        if os.path.isdir(path):
            got, notes = read_step_tests(path, controller, warn)
            for n in notes:
                log(f'note: {n}')
            tests += got
        elif os.path.isfile(path):
            tests.append(read_json(path, controller))
        else:
            raise UsageError(f'{path}: no such bag directory or JSON file')
        log(f'read {path}: {len(tests)} recording(s) so far')
    return tests


def plant_yaml(plant: cfg.PlantParams, header: list[str],
               notes: dict[str, str] | None = None) -> str:
    """
    Render a plant as a ``motor_sim`` parameter file, each field under its description.

    ``notes``: field -> a comment line written under the description (the estimate).
    """
    notes = notes or {}
    lines = [f'# {h}' for h in header] + ["'/**/motor_sim':", '  ros__parameters:']
    for name, spec in cfg.field_specs(cfg.PlantParams).items():
        unit = f' [{spec["unit"]}]' if spec['unit'] else ''
        lines.append(f'    # {spec["doc"]}{unit}')
        if name in notes:
            lines.append(f'    # {notes[name]}')
        lines.append(f'    {name}: {getattr(plant, name)!r}')
    return '\n'.join(lines) + '\n'


def estimate_note(e: ident.Estimate) -> str:
    """Say an estimate in one line: its 95 % interval, or its status and why it has none."""
    if e.status == 'identified':
        lo, hi = ident.interval_digits(*e.ci95, digits=6, value=e.value)
        return f'identified, 95 % interval [{lo}, {hi}] {e.unit}'.rstrip()
    return f'{e.status}, no interval: {e.reason}'


def run(args: argparse.Namespace) -> int:
    """Run ``dcmotor identify``."""
    if args.validate_every < 0 or args.max_nfev < 1:
        raise UsageError('--validate-every must be >= 0 and --max-nfev >= 1')
    free = [n.strip() for n in args.free.split(',') if n.strip()]

    def log(text: str) -> None:
        if not args.quiet:
            print(f'dcmotor identify: {text}', file=sys.stderr, flush=True)

    skipped: list[str] = []  # the bag pieces that cannot be read, one line each

    def warn(text: str) -> None:
        skipped.append(text)
        print(f'dcmotor identify: warning: {text}', file=sys.stderr, flush=True)

    nominal, controller = load_config(args.config, args.namespace)
    try:  # what the fit is given, refused before it starts
        params, _ = ident.free_parameters(free, nominal)
        if not params:
            raise IdentificationError(f'none of {", ".join(free) or "()"} is a PlantParams '
                                      'field: nothing to identify')
    except IdentificationError as exc:
        raise UsageError(f'--free: {exc}') from None
    check_outputs(args.out, {'--json': args.json}, overwrite=args.overwrite)
    k = args.validate_every
    try:
        tests = _read(args.inputs, controller, log, warn)
        out = {i for i in range(len(tests)) if k and len(tests) >= k and (i + 1) % k == 0}
        held = [t for i, t in enumerate(tests) if i in out]
        fitted = [t for i, t in enumerate(tests) if i not in out]
        # Too few samples or no excitation: the input is refused, before the fit.
        ident.check_recordings(fitted, nominal, len(params))
    except IdentificationError as exc:
        raise UsageError(str(exc)) from None
    log(f'fitting {", ".join(free)} to {len(fitted)} recording(s), {len(held)} held out')
    try:
        result = ident.identify(fitted, nominal, free, max_nfev=args.max_nfev,
                                progress=lambda n, c: log(f'simulation {n}: cost {c:.6g}'))
    except IdentificationError as exc:  # a failure of the work: exit code 1
        raise IdentificationError(f'the fit failed: {exc} (change --free, --config or the '
                                  'recordings)') from None
    for name, why in result.skipped.items():
        if name in result.estimates:
            print(f'dcmotor identify: warning: {name}: {why}', file=sys.stderr, flush=True)
        else:
            log(f'note: {name} {why}')
    fits = result.fits + ident.validate(result, held) if held else result.fits
    os.makedirs(args.out, exist_ok=True)
    doc = result.to_dict()
    doc['fit_percent'] = [dataclasses.asdict(f) for f in fits]
    doc['inputs'] = list(args.inputs)
    doc['skipped_pieces'] = skipped
    doc['controller'] = dataclasses.asdict(tests[0].controller)
    written = [os.path.join(args.out, 'identified.yaml')]
    with open(written[0], 'w', encoding='utf-8') as fh:
        fh.write(plant_yaml(result.params, [
            'motor_sim parameters identified by dcmotor identify from '
            + ', '.join(os.path.basename(p.rstrip('/')) for p in args.inputs),
            'identified: ' + ', '.join(f'{k}' for k in result.estimates) + '; the rest nominal',
            'Use with `dcmotor simulate --config identified.yaml`.'],
            {k: estimate_note(e) for k, e in result.estimates.items()}))
    written.append(write_json(os.path.join(args.out, 'identify.json'), doc))
    if args.json:
        written.append(write_json(args.json, doc))
    written.append(_plot(os.path.join(args.out, 'identify.png'), result, fitted, held, fits))
    _print(result, fits)
    for path in written:
        log(f'wrote {path}')
    return 0


def _print(result: ident.Identification, fits: tuple) -> None:
    print(f'{"parameter":<22} {"nominal":>12} {"identified":>12} {"95 % interval":>27}')
    for e in result.estimates.values():
        ci = f'none: {e.status} ({e.reason})'
        if e.status == 'identified':
            lo, hi = ident.interval_digits(*e.ci95, digits=6, value=e.value)
            ci = f'[{lo}, {hi}] {e.unit}'
        print(f'{e.name:<22} {e.nominal:>12.6g} {e.value:>12.6g}   {ci}')
    for kind, flag in (('fitted', True), ('held out', False)):
        sel = [f for f in fits if f.fitted == flag]
        if sel:
            print(f'fit % ({kind}, {len(sel)}): velocity min {min(f.velocity for f in sel):.2f} '
                  f'median {np.median([f.velocity for f in sel]):.2f}, current min '
                  f'{min(f.current for f in sel):.2f} median '
                  f'{np.median([f.current for f in sel]):.2f}')


def _plot(path: str, result: ident.Identification, fitted: list, held: list,
          fits: tuple, most: int = 6) -> str:
    """Measured vs identified (and nominal) velocity and current, one row per recording."""
    from dcmotor_ros.outputs import plots  # noqa: F401 - selects the headless backend
    import matplotlib.pyplot as plt
    shown = fitted[:most - min(len(held), most // 2)] + held[:most // 2]
    by_name = {f.name: f for f in fits}
    sims = ident.predict([result.params, result.nominal], shown)
    fig, axes = plt.subplots(len(shown), 2, figsize=(11, 2.4 * len(shown) + 0.6), squeeze=False)
    for row, (test, sim) in enumerate(zip(shown, sims)):
        f = by_name[test.name]
        kind = 'fitted' if f.fitted else 'held out'
        for col, (sig, unit, fp) in enumerate((('velocity', 'rad/s', f.velocity),
                                               ('current', 'A', f.current))):
            ax = axes[row, col]
            j = ident.SIGNALS.index(sig)
            ax.plot(test.t, test.signal(sig), color='k', lw=1.6, label='measured')
            ax.plot(test.t, sim[0, j], color='tab:orange', lw=1.0, ls='--',
                    label=f'identified (fit {fp:.1f} %)')
            ax.plot(test.t, sim[1, j], color='tab:blue', lw=0.8, alpha=0.6,
                    label='nominal model')
            ax.set_ylabel(f'{sig} [{unit}]')
            ax.set_title(f'{test.name} ({kind})', fontsize=8)
            ax.legend(fontsize=7, loc='best')
            ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel('time [s]')
    fig.suptitle(f'dcmotor identify: {len(shown)} of {len(fitted) + len(held)} recordings',
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
