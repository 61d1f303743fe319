# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
``dcmotor hil``: the whole HIL system in an isolated domain; GA tuning or one live evaluation.

Brings up N rigs (``motor_sim`` + ``pid_controller`` in ``/rig0`` ... ``/rigN-1``, lockstep
unless ``--realtime``) and the ``ga_tuner`` as processes, in a free ROS domain with
localhost-only discovery (``--domain-id`` / ``--network`` to do otherwise), shows the tuner's
progress, and leaves everything in ``--out``.  ``--gains KP KI KD WD`` evaluates one gain set
through the live loop instead, without a GA.

The processes are children of a :class:`~dcmotor_ros.hil.supervisor.Supervisor`: they cannot
outlive this command (even SIGKILLed), a rig's process that dies is named at once and restarted
(at most :data:`MAX_RESTARTS` times per rig; the evaluation in flight is retried), and SIGINT,
SIGTERM and SIGHUP all stop the run cleanly (the tuner closes the bag and keeps the checkpoint;
exit code 130, 143, 129).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import signal
import sys
import threading
import time
from typing import Any

from dcmotor_ros.commands._args import (add_overwrite_argument, add_scheduling_arguments,
                                        check_gains, check_memory, check_outputs, Given, given,
                                        number, scheduling_overrides, setting, UsageError)
from dcmotor_ros.commands.simulate import format_metrics, response_json
from dcmotor_ros.core.config import field_specs, PlantParams, read_params_file, SimNodeParams
from dcmotor_ros.core.errors import CheckpointError
from dcmotor_ros.core.metrics import metric_names
from dcmotor_ros.core.objective import NOISE_BAND
from dcmotor_ros.core.problem import parse_bounds
from dcmotor_ros.core.simulate import Scenario
from dcmotor_ros.hil import processes as pr
from dcmotor_ros.hil import settings as st
from dcmotor_ros.hil import supervisor as sv
from dcmotor_ros.outputs.files import ros_params_yaml, write_json

HELP = 'Run the HIL system (rigs + ga_tuner) in an isolated ROS domain and tune the PID.'

#: Defaults of ``dcmotor hil`` that differ from the node's: one rig (a lockstep rig keeps about
#: a core busy, so on 2 cores a second rig slows a run down: docs/benchmarks.md, the tuner) and a
#: 1 s horizon.
DEMO = {'rigs': 1, 'horizon': 1.0}
#: Restarts of a rig's processes (simulator or controller) before the rig is left down.
MAX_RESTARTS = 3
#: Seconds the ga_tuner has to stop after a signal (the rigs' loops restored, the bag closed).
TUNER_STOP_TIMEOUT = 60.0
#: Seconds between two notices while something is waited for.
NOTICE = 5.0
#: Off a terminal, the least seconds between two progress lines of a GA on the model.
PROGRESS_LINE_PERIOD = 2.0
#: The largest ROS domain id (the DDS port of a higher one does not fit: 0-232 on Linux).
MAX_DOMAIN_ID = 232
#: Rows of ``ARRAYS`` float64 samples (96 bytes a tick) one live recording is counted as: its
#: raw messages (5 topics a tick, about 60-150 bytes each as Python objects) and their arrays;
#: an upper estimate, not measured.
LIVE_ARRAYS = 8
#: The flags of the ga_tuner's settings: flag dest -> setting (a resumed run keeps the
#: checkpoint's problem settings, so such a flag must agree with it).
SETTINGS = {'fitness': 'fitness', 'noise_std': 'measurement_noise_std', 'mode': 'mode',
            'profile': 'profile', 'population': 'population_size',
            'generations': 'max_generations', 'model_population_size': 'model_population_size',
            'model_generations': 'model_generations', 'seed': 'seed',
            'min_phase_margin': 'min_phase_margin', 'setpoint': 'setpoint',
            'horizon': 'horizon', 'top_k': 'hybrid_top_k',
            'calibration_tolerance': 'calibration_tolerance',
            'calibration_rounds': 'calibration_rounds', 'storage': 'storage'}
#: Flags of a GA run that one live evaluation (``--gains``) has no use for.
GA_ONLY = ('mode', 'rigs', 'population', 'generations', 'model_population_size',
           'model_generations', 'profile', 'seed', 'min_phase_margin', 'top_k',
           'calibration_tolerance', 'calibration_rounds', 'storage')
#: The results directory when neither --out nor --resume names one.
DEFAULT_OUT = 'hil_results'


def _setting(name: str):
    """Return the argparse type of a flag that sets the ga_tuner parameter ``name``."""
    return setting(st.TunerSettings, name)


def _choices(name: str) -> tuple[str, ...]:
    """Return the values the ga_tuner parameter ``name`` allows."""
    return field_specs(st.TunerSettings)[name]['choices']


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Declare the flags of ``dcmotor hil``."""
    d = {k: v[0] for k, v in st.PARAMETERS.items()}
    parser.add_argument('--fitness', default=d['fitness'], action=Given, metavar='SPEC',
                        help='objective: a metric or a weighted sum such as itae+10*overshoot; '
                        f'metrics: {", ".join(metric_names())} (default: itae)')
    parser.add_argument('--noise-std', type=_setting('measurement_noise_std'), action=Given,
                        metavar='RAD_S',
                        default=d['measurement_noise_std'],
                        help='standard deviation of the measured velocity\'s noise: a '
                        f'sustained oscillation must swing more than {NOISE_BAND:g} times it '
                        '(calibrated mode: the identified noise instead) (default: 0)')
    parser.add_argument('--mode', choices=_choices('mode'), action=Given, default=d['mode'],
                        help="'hil': every individual on the live loop; 'hybrid': GA on the "
                        "model read from the simulator, top k re-scored live; 'calibrated': the "
                        'rig identified from live experiments (its parameters never read), GA '
                        "on that model, top k verified live, in rounds; 'model': GA on the "
                        'model only (default: hil)')
    parser.add_argument('--rigs', type=number(int, 1), action=Given, default=DEMO['rigs'],
                        metavar='N', help='simulator + controller pairs, evaluated '
                        f'concurrently (default: {DEMO["rigs"]})')
    parser.add_argument('--max-generations', '--generations', dest='generations', action=Given,
                        type=_setting('max_generations'), default=d['max_generations'],
                        metavar='N',
                        help='the live GA (mode hil): maximum generations (default: '
                        f'{d["max_generations"]}; --generations: its former name)')
    parser.add_argument('--population-size', '--population', dest='population', action=Given,
                        type=_setting('population_size'), default=d['population_size'],
                        metavar='N',
                        help='the live GA: individuals per generation (default: '
                        f'{d["population_size"]}; --population: its former name)')
    parser.add_argument('--model-generations', type=_setting('model_generations'), action=Given,
                        default=d['model_generations'], metavar='N',
                        help='the GA on a model (modes model, hybrid, calibrated): maximum '
                        f'generations (default: {d["model_generations"]})')
    parser.add_argument('--model-population-size', type=_setting('model_population_size'),
                        action=Given,
                        default=d['model_population_size'], metavar='N',
                        help='the GA on a model: individuals per generation (default: '
                        f'{d["model_population_size"]})')
    parser.add_argument('--profile', choices=_choices('profile'), action=Given,
                        default=d['profile'],
                        help='GA profile (default: default)')
    parser.add_argument('--seed', type=_setting('seed'), action=Given, default=d['seed'],
                        metavar='N', help='GA seed (default: 0)')
    parser.add_argument('--min-phase-margin', type=_setting('min_phase_margin'), action=Given,
                        default=d['min_phase_margin'], metavar='DEG',
                        help='the GA on a model (modes model, hybrid, calibrated): smallest '
                        'phase margin of the velocity loop on the model [deg], 0 <= DEG < 180; '
                        'refused in mode hil (default: 0, off)')
    parser.add_argument('--horizon', type=_setting('horizon'), action=Given,
                        default=DEMO['horizon'], metavar='S',
                        help=f'recorded time per evaluation [s] (default: {DEMO["horizon"]:g})')
    parser.add_argument('--setpoint', type=_setting('setpoint'), action=Given,
                        default=d['setpoint'],
                        metavar='RAD_S', help='setpoint step [rad/s] (default: 36.652)')
    parser.add_argument('--bounds', action='append', default=[], metavar='GENE=LO:HI',
                        help="gene ranges over the paper's kp=0:10, ki=0:100, kd=0:10, wd=1:50; "
                        'comma-separated or repeated, e.g. --bounds kp=0:20,kd=0:20; calibrated '
                        'mode widens the default bounds its model\'s best sits on, never bounds '
                        'given here')
    parser.add_argument('--top-k', type=_setting('hybrid_top_k'), action=Given,
                        default=d['hybrid_top_k'],
                        metavar='K', help='hybrid, calibrated: individuals of the model verified '
                        'live (per round) (default: 3)')
    parser.add_argument('--calibration-tolerance', type=_setting('calibration_tolerance'),
                        action=Given,
                        default=d['calibration_tolerance'], metavar='REL',
                        help='calibrated: relative model-vs-live gap that ends the calibration '
                        '(default: 0.02)')
    parser.add_argument('--calibration-rounds', type=_setting('calibration_rounds'),
                        action=Given,
                        default=d['calibration_rounds'], metavar='N',
                        help='calibrated: re-identifications after the first round, at most '
                        '(default: 3)')
    parser.add_argument('--out', metavar='DIR',
                        help='results directory; one that holds an earlier run\'s results is '
                        'refused without --overwrite (default: the --resume checkpoint\'s '
                        f'directory, else {DEFAULT_OUT})')
    add_overwrite_argument(parser)
    parser.add_argument('--storage', choices=_choices('storage'), action=Given,
                        default=d['storage'],
                        help='bag storage (default: mcap)')
    parser.add_argument('--realtime', action='store_true',
                        help='run the simulators in real time (1 kHz timer) instead of lockstep')
    parser.add_argument('--apply-best', action='store_true',
                        help='set the best gains on the controllers at the end')
    parser.add_argument('--resume', metavar='CHECKPOINT',
                        help='continue an interrupted run (DIR/checkpoint.json) with its '
                        'settings: a flag that contradicts them is refused; not a calibrated run')
    parser.add_argument('--domain-id', type=number(int, 0, high=MAX_DOMAIN_ID), default=None,
                        metavar='N',
                        help='use this ROS domain instead of a free one')
    parser.add_argument('--network', action='store_true',
                        help='allow discovery beyond localhost (default: localhost only)')
    add_scheduling_arguments(parser)
    parser.add_argument('--wait-timeout', type=_setting('wait_timeout'), default=60.0,
                        metavar='S', help='give up when the rigs are not up after S s '
                        '(default: 60)')
    parser.add_argument('--abort-current', type=_setting('abort_current'),
                        default=d['abort_current'],
                        metavar='A', help='safety supervisor: abort an evaluation whose '
                        "|current| exceeds A (default 0: 3 x the controller's current_limit)")
    parser.add_argument('--abort-velocity', type=_setting('abort_velocity'),
                        default=d['abort_velocity'],
                        metavar='RAD_S', help='abort an evaluation whose |velocity| exceeds '
                        'RAD_S (default 0: max(3 |setpoint|, |setpoint| + 10))')
    parser.add_argument('--gains', type=number(float), nargs=4, metavar=('KP', 'KI', 'KD', 'WD'),
                        help='evaluate this gain set once on the live loop (no GA)')
    parser.add_argument('--json', metavar='FILE',
                        help='with --gains: write the recorded response and metrics (the JSON '
                        'of dcmotor simulate --json)')
    parser.add_argument('--sim-params', metavar='RIG_YAML',
                        help='parameter file of every rig\'s motor_sim (e.g. '
                        'config/rigs/sticky.yaml); the tuner is not told what is in it')
    parser.add_argument('--quiet', action='store_true', help='no progress output')


# ---------------------------------------------------------------------------------------------

class ProgressLines:
    """
    Off a terminal: which of the ga_tuner's progress messages get a line of their own.

    Every one that changes the live counts (each live generation), a new stage and the last of
    one; the generations of a GA on the model (milliseconds each, hundreds of them) at most one
    per ``period`` s.
    """

    def __init__(self, period: float = PROGRESS_LINE_PERIOD) -> None:
        self.period = period
        self._said: tuple = ()
        self._said_at = -math.inf

    def __call__(self, progress: dict, done: int, total: int, now: float) -> bool:
        """Return whether ``progress`` (its key -> value strings) at time ``now`` gets a line."""
        key = (progress.get('stage'), *(progress.get(k) for k in ('valid', 'rejected', 'failed',
                                                                  'retries')))
        if key != self._said or done >= total or now - self._said_at >= self.period:
            self._said, self._said_at = key, now
            return True
        return False


class _Session:
    """
    This command's rclpy node in the run's domain, spun in a thread of its own.

    Follows ``/ga_tuner/progress`` (a tqdm bar on a terminal, else lines; not with ``quiet``)
    and tells the rigs' runners in the ga_tuner which process of their rig died
    (:data:`~dcmotor_ros.hil.supervisor.EXIT_TOPIC`).
    """

    def __init__(self, env: dict, quiet: bool) -> None:
        _adopt(env)
        from diagnostic_msgs.msg import DiagnosticStatus
        from dcmotor_ros.ros.qos import DIAGNOSTICS_QOS, PROGRESS_QOS
        from dcmotor_ros.ros.session import Session
        self.quiet = quiet
        self.bar = None
        self.last: dict[str, str] = {}
        self._lines = ProgressLines()
        self._status = DiagnosticStatus
        self._qos = DIAGNOSTICS_QOS
        self._exits: dict[str, Any] = {}
        self.session = Session('single', period=0.1)
        self.node = self.session.add_node('dcmotor_hil', start_parameter_services=False)
        if not quiet:
            self.node.create_subscription(DiagnosticStatus, '/ga_tuner/progress',
                                          self._on_msg, PROGRESS_QOS)
        self.session.start()

    def announce(self, rigs: list[str]) -> None:
        """Create the exit publishers of ``rigs`` (before the tuner starts: matched early)."""
        from dcmotor_ros.hil.settings import rig_topic
        for rig in rigs:
            self._exits[rig] = self.node.create_publisher(
                self._status, rig_topic(rig, sv.EXIT_TOPIC), self._qos)

    def process_exit(self, child: sv.Child, code: int, text: str) -> None:
        """Tell the ga_tuner's runner of ``child``'s rig that it died (``text`` says how)."""
        pub = self._exits.get(child.rig)
        if pub is not None:
            pub.publish(self._status(level=self._status.ERROR, name=child.name,
                                     hardware_id=child.rig, message=text))

    def _on_msg(self, msg: Any) -> None:
        kv = {v.key: v.value for v in msg.values}
        self.last = kv
        total = int(float(kv.get('expected_evaluations') or 0) or 0)
        done = int(float(kv.get('evaluations') or 0) or 0)
        line = (f'{msg.message}: {done}/{total} evaluations, best {kv.get("best_cost")} at '
                f'[{kv.get("best_gains")}], ETA {float(kv.get("eta_s") or 0):.0f} s')
        if kv.get('valid') is not None and kv.get('stage') != 'done':
            line += (f' (valid {kv.get("valid")}, rejected {kv.get("rejected")}, failed '
                     f'{kv.get("failed")}, retries {kv.get("retries")})')
        if sys.stderr.isatty():
            if self.bar is None:
                from tqdm import tqdm
                self.bar = tqdm(total=max(total, 1), unit='eval', desc='ga_tuner',
                                file=sys.stderr, dynamic_ncols=True)
            if total and self.bar.total != total:
                self.bar.total = total
            self.bar.update(max(done - self.bar.n, 0))
            self.bar.set_postfix_str(f'best {kv.get("best_cost")}')
        elif self._lines(kv, done, total, time.monotonic()):
            print(f'ga_tuner: {line}', file=sys.stderr, flush=True)

    def close(self) -> None:
        self.session.close(timeout=2.0)
        if self.bar is not None:
            self.bar.close()


def _adopt(env: dict) -> None:
    """Put this process in the run's domain (before its own rclpy.init)."""
    for key in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'RMW_IMPLEMENTATION',
                'ROS_STATIC_PEERS'):
        if key in env:
            os.environ[key] = env[key]
        else:
            os.environ.pop(key, None)


def _settings(args: argparse.Namespace) -> dict:
    """Return the ga_tuner's parameters of this run, checked by the node's own rules."""
    values = {key: getattr(args, dest) for dest, key in SETTINGS.items()}
    values.update({
        # Bounds given are kept as given; the calibration widens only its default ones.
        'widen_bounds': not args.bounds,
        'rigs': [f'/rig{i}' for i in range(args.rigs)], 'output_dir': os.path.abspath(args.out),
        'apply_best': args.apply_best, 'resume': os.path.abspath(args.resume) if args.resume
        else '', 'wait_timeout': args.wait_timeout, 'abort_current': args.abort_current,
        'abort_velocity': args.abort_velocity,
    })
    try:
        bounds = parse_bounds(args.bounds)
    except ValueError as exc:
        raise UsageError(f'--bounds: {exc}') from None
    values['bounds'] = {g: [float(lo), float(hi)] for g, (lo, hi) in bounds.items()}
    st.check_run(st.from_mapping(values))  # the node's checks, before anything starts
    return values


def _resumed(args: argparse.Namespace, values: dict) -> None:
    """
    Take the ``--resume`` checkpoint's problem settings into ``values`` and ``args``.

    Raises
    ------
    UsageError
        For a flag given with another value than the checkpoint's.
    CheckpointError
        For a file that is not a ga_tuner checkpoint, or one of a calibrated run.

    """
    from dcmotor_ros.hil.tuning import resumed_settings
    saved, changes, _, _ = resumed_settings(st.from_mapping(values))
    if saved.mode == 'calibrated':
        raise CheckpointError(f'{args.resume}: a calibrated run cannot be resumed (its '
                              'identification recordings are not in the checkpoint): start it '
                              'again without --resume')
    flags = {**given(args), **({'bounds': '--bounds'} if args.bounds else {})}
    for dest, key in (*SETTINGS.items(), ('bounds', 'bounds')):
        if key in changes and dest in flags:
            was = saved.to_dict()[key]
            raise UsageError(f'{flags[dest]}: the checkpoint was started with {was!r}; '
                             f'--resume continues that run as it was, so drop {flags[dest]} or '
                             'start a new run')
        if key in changes:
            values[key] = saved.to_dict()[key]
            if dest != 'bounds':
                setattr(args, dest, values[key])


def check(args: argparse.Namespace) -> dict | None:
    """
    Refuse what would fail later, before any process starts (one line each, exit code 2).

    Flags of a GA run with ``--gains``; the gains with the pid_controller's own rules; the
    ``--resume`` checkpoint parsed and checked (a calibrated run's is refused, a flag that
    contradicts it too); the settings with the ga_tuner's own rules; every output path
    (:func:`~dcmotor_ros.commands._args.check_outputs`); the memory that the recordings (and
    the model of the population) need.

    Returns
    -------
    dict or None
        The ga_tuner's parameters of a GA run (None with ``--gains``).

    Raises
    ------
    UsageError, CheckpointError
        Naming the flag, the value and the rule.

    """
    if args.json and args.gains is None:
        raise UsageError('--json: only with --gains (a tuning run writes DIR/results.json)')
    if args.gains is not None:
        idle = [f for dest, f in given(args).items() if dest in GA_ONLY]
        idle += ['--bounds'] * bool(args.bounds) + ['--apply-best'] * args.apply_best + \
            ['--resume'] * bool(args.resume)
        if idle:
            them = 'them' if len(idle) > 1 else 'it'
            raise UsageError(f'{", ".join(idle)}: no use with --gains (one live evaluation on '
                             f'one rig, no GA): drop {them}, or drop --gains')
    args.scheduling = scheduling_overrides(args, args.realtime)
    if args.out is None:
        args.out = os.path.dirname(args.resume) or '.' if args.resume else DEFAULT_OUT
    if args.sim_params:
        # Checked here, so that a bad file fails at once and not in N rig processes; the tuner
        # never reads it (it meets the rig through its topics and parameters only).
        read_params_file(args.sim_params, 'motor_sim', (PlantParams, SimNodeParams))
        args.sim_params = os.path.abspath(args.sim_params)
    values = _settings(args)
    if args.gains is not None:
        args.gains = list(check_gains('--gains', args.gains))
    elif args.resume:
        _resumed(args, values)
    check_outputs(args.out, {'--json': args.json}, overwrite=args.overwrite, resume=args.resume)
    samples = Scenario(horizon=args.horizon).samples(1.0 / PlantParams().rate_hz)
    # A generation's recordings are held together (and scored, and in hybrid mode modelled).
    rows = (1 if args.gains is not None else args.population) * (1 + LIVE_ARRAYS)
    what = f'--horizon {args.horizon:g} s'
    check_memory(what if args.gains is not None else f'{what} with --population '
                 f'{args.population}', rows, samples)
    return None if args.gains is not None else values


def _params_file(values: dict, out: str) -> str:
    """Write the ga_tuner's parameters to ``out/ga_tuner_params.yaml``; return its path."""
    path = os.path.join(out, 'ga_tuner_params.yaml')
    entries = []
    for key, value in values.items():  # a mapping (bounds) is its dotted parameters
        pairs = value.items() if isinstance(value, dict) else [('', value)]
        entries += [(f'{key}.{sub}' if sub else key, v, '') for sub, v in pairs]
    with open(path, 'w', encoding='utf-8') as fh:
        fh.write(ros_params_yaml('/**/ga_tuner', entries, [
            'Parameters dcmotor hil gave the ga_tuner (--ros-args --params-file).']))
    return path


def run(args: argparse.Namespace) -> int:
    """Run ``dcmotor hil``."""
    values = check(args)
    os.makedirs(args.out, exist_ok=True)
    env = pr.isolated_env(args.domain_id, args.network)
    where = (f'ROS_DOMAIN_ID={env["ROS_DOMAIN_ID"]}, '
             f'{"network" if args.network else "localhost only"}')
    if values is None:
        return _single(args, env, where)
    return _tune(args, values, env, where)


def _log(text: str) -> None:
    print(f'dcmotor hil: {text}', file=sys.stderr, flush=True)


def _supervisor(args: argparse.Namespace, env: dict) -> sv.Supervisor:
    return sv.Supervisor(env, os.path.join(args.out, 'logs'), MAX_RESTARTS, _log)


def _stop_tuner(tuner: sv.Child) -> int:
    """Ask the ga_tuner to stop (SIGINT) and wait, saying so; SIGKILL after the timeout."""
    tuner.send(signal.SIGINT)
    t0 = time.monotonic()
    while tuner.wait(NOTICE) is None:
        waited = time.monotonic() - t0
        if waited >= TUNER_STOP_TIMEOUT:
            _log(f'the ga_tuner did not stop within {TUNER_STOP_TIMEOUT:g} s: killed')
            return tuner.stop(signal.SIGKILL)
        _log(f'waiting for the ga_tuner to restore the rigs and close the bag '
             f'({waited:.0f} s of {TUNER_STOP_TIMEOUT:g} s)')
    return tuner.returncode


def _resumable(args: argparse.Namespace, started: float) -> str:
    """Say what an interrupted run leaves to ``--resume``, from the mode and ``--out``."""
    from dcmotor_ros.hil.tuning import resume_advice
    return resume_advice(args.mode, os.path.join(args.out, 'checkpoint.json'), started,
                         args.resume or '', lambda path: f'--resume {path}')


def _work_code(code: int) -> int:
    """
    Return the exit code of a run whose ga_tuner ended with ``code`` (its ``returncode``).

    A tuner killed by a signal, or one that refused a setting after the rigs had started (its
    code 2), is a failure of the work (1): code 2 means input refused before anything started.
    """
    return 1 if code < 0 or code == 2 else code


def _tune(args: argparse.Namespace, values: dict, env: dict, where: str) -> int:
    rigs = values['rigs']
    params = _params_file(values, args.out)
    system = _supervisor(args, env)
    t0 = time.monotonic()
    started = time.time()  # a checkpoint older than this is not of this run
    mode = 'real time' if args.realtime else 'lockstep'
    if not args.quiet:
        budget = (f'population {args.population}, {args.generations} generations live'
                  if args.mode == 'hil' else f'population {args.model_population_size}, '
                  f'{args.model_generations} generations on the model')
        print(f'dcmotor hil: {args.rigs} rig(s) in {mode} + ga_tuner ({args.mode} mode, '
              f'{args.fitness}, {budget}) in {where}; logs in '
              f'{os.path.join(args.out, "logs")}', file=sys.stderr)
    session = None
    tuner = None
    code = 1
    interrupted = None
    with sv.handle_signals():
        try:
            if args.mode != 'model':
                for rig in rigs:
                    system.start_rig(rig, not args.realtime, args.sim_params,
                                     scheduling=args.scheduling)
            session = _Session(env, args.quiet)
            session.announce(rigs)
            system.on_death.append(session.process_exit)
            tuner = system.start('ga_tuner', sv.tuner_command(params))
            system.serve(lambda child, _: child is tuner)
            code = tuner.returncode
        except KeyboardInterrupt as exc:
            interrupted = exc
            if tuner is not None:
                _stop_tuner(tuner)
        finally:
            if session is not None:
                session.close()
            system.stop()
    wall = time.monotonic() - t0
    if interrupted is not None:
        code = sv.exit_code(interrupted)
    if args.quiet:
        return _work_code(code)
    if code == 0:
        _summary(args.out, wall)
    elif interrupted is not None or code == 130:
        why = f' by {interrupted}' if interrupted is not None else ''
        closed = 'the bag is closed; ' if tuner is not None and tuner.returncode == 130 else ''
        print(f'dcmotor hil: interrupted{why} after {wall:.0f} s; {closed}'
              f'{_resumable(args, started)}', file=sys.stderr)
    else:
        print(f'dcmotor hil: the ga_tuner failed ({sv.exit_text(code)}); its last lines:\n'
              + (tuner.tail() if tuner else ''), file=sys.stderr)
    return _work_code(code)


def _summary(out: str, wall: float) -> None:
    import json
    with open(os.path.join(out, 'results.json'), encoding='utf-8') as fh:
        doc = json.load(fh)
    g = doc['gains']
    c = doc['evaluation_counts']
    print(f'best gains   kp={g["kp"]:.6g} ki={g["ki"]:.6g} kd={g["kd"]:.6g} wd={g["wd"]:.6g}')
    src = 'live loop' if doc['cost_source'] == 'hil' else 'model'
    print(f'cost         {doc["cost"]:.6g} ({doc["objective"]}, {src}); model of the same gains '
          f'{doc["model_cost"]:.6g}')
    print(f'evaluations  {doc["evaluations"]} GA ({c["valid"]} valid live, {c["rejected"]} '
          f'rejected, {c["failed"]} failed, {c["retries"]} retries), {wall:.0f} s in all')
    if doc['mode'] == 'calibrated':
        live = doc['live_evaluations']
        gaps = ', '.join('n/a' if r['gap'] is None else f'{100 * r["gap"]:.3g} %'
                         for r in doc['calibration_rounds'])
        print(f'calibrated   {live["total"]} live runs ({live["experiments"]} experiments, '
              f'{live["verifications"]} verifications, {live["retries"]} retries); '
              f'model-vs-live gap per round: {gaps}')
        print('identified   ' + ', '.join(f'{k}={v:.5g}' for k, v in doc['identified'].items()))
        gap, spread = doc.get('gap'), doc.get('noise_spread') or 0.0
        noise = f' + 2 x {100 * spread:.3g} % of noise spread' if spread else ''
        print(('converged    ' if doc.get('converged') else 'NOT CONVERGED ') +
              f'the picked gains are {"n/a" if gap is None else f"{100 * gap:.3g} %"} from their '
              f'model cost (tolerance {100 * doc["calibration_tolerance"]:g} %{noise})')
        bounds = doc.get('bounds_used') or {}
        print('bounds       ' + ', '.join(f'{k} {lo:g}..{hi:g}' for k, (lo, hi) in bounds.items())
              + (f' (widened: {"; ".join(doc["bounds_widened"])})' if doc.get('bounds_widened')
                 else ''))
    print(f'results in   {os.path.abspath(out)}/')
    for key in ('report.md', 'response', 'convergence', 'overlay', 'pid_controller.yaml',
                'pid_controller.load.yaml', 'results.json'):
        if key in doc['files']:
            print(f'  {os.path.basename(doc["files"][key])}')
    for bag in doc['bags']:
        print(f'  {os.path.basename(bag)}/  (rosbag2, {doc["settings"]["storage"]})')


def _single(args: argparse.Namespace, env: dict, where: str) -> int:
    """Evaluate ``--gains`` once on one live rig; print and write its response."""
    _adopt(env)
    from dcmotor_ros.core.objective import Objective
    from dcmotor_ros.core.simulate import Scenario
    from dcmotor_ros.hil.runner import RigRunner
    from dcmotor_ros.hil.safety import Safety
    from dcmotor_ros.ros.session import Session
    system = _supervisor(args, env)
    stop = threading.Event()
    result: list[int] = []
    errors: list[BaseException] = []
    session = runner = worker = None
    with sv.handle_signals():
        try:
            system.start_rig('/rig0', not args.realtime, args.sim_params,
                             scheduling=args.scheduling)
            session = Session('single')
            node = session.add_node('dcmotor_hil')
            rec_node = session.add_node('dcmotor_hil_recorder', spun=False,
                                        start_parameter_services=False)
            session.start()
            scenario = Scenario(setpoint=args.setpoint, horizon=args.horizon)
            runner = RigRunner(node, rec_node, '/rig0', '/motor_sim', '/pid_controller',
                               scenario, Objective.parse(args.fitness,
                                                         noise_std=args.noise_std),
                               wait_timeout=args.wait_timeout, stop=stop,
                               log=lambda t: print(t, file=sys.stderr),
                               safety=Safety(abort_current=args.abort_current,
                                             abort_velocity=args.abort_velocity))
            system.on_death.append(lambda child, code, text: runner.fault(text))

            def work() -> None:
                try:
                    result.append(_evaluate(args, runner, stop, where))
                except BaseException as exc:  # noqa: BLE001 - re-raised in the main thread
                    errors.append(exc)
                finally:
                    system.wake()

            worker = threading.Thread(target=work, name='evaluation', daemon=True)
            worker.start()
            system.serve(lambda child, code: False)  # deaths restarted until the work is done
            worker.join()
            if errors:
                raise errors[0]
            return result[0]
        except KeyboardInterrupt as exc:
            stop.set()
            if worker is not None:
                _join(worker, 'the evaluation to stop', 2 * NOTICE)
            return sv.exit_code(exc)
        finally:
            stop.set()
            if runner is not None:
                runner.close()
            if session is not None:
                session.close(timeout=2.0)
            system.stop()


def _join(thread: threading.Thread, what: str, timeout: float) -> None:
    """Join ``thread`` up to ``timeout`` s, saying what is waited for every NOTICE s."""
    t0 = time.monotonic()
    while thread.is_alive() and time.monotonic() - t0 < timeout:
        thread.join(NOTICE)
        if thread.is_alive():
            _log(f'waiting for {what} ({time.monotonic() - t0:.0f} s of {timeout:g} s)')


def _cost_text(objective: Any, cost: float, resp: Any) -> str:
    """Write a cost, with the reason of its penalty when it is one: ``1e+09 (penalized: ...)``."""
    from dcmotor_ros.core.objective import PENALTY
    if cost < PENALTY:
        return f'{cost:.6g}'
    reason = objective.penalty_reasons(resp.t, resp.velocity, resp.reference, resp.voltage)[0]
    return f'{cost:.6g} (penalized: {reason})'


def _evaluate(args: argparse.Namespace, runner: Any, stop: threading.Event, where: str) -> int:
    """Wait for the rig, score ``--gains`` on it, print the result; return the exit code."""
    from dcmotor_ros.core.simulate import simulate
    from dcmotor_ros.hil.pool import RigPool
    from dcmotor_ros.hil.settings import TunerSettings
    from dcmotor_ros.core.metrics import metrics_of
    runner.wait_ready()
    pool = RigPool([runner], TunerSettings().max_retries, stop,
                   log=lambda t: print(t, file=sys.stderr))
    ev, rec = pool.evaluate([args.gains], -1, None)[0]
    if rec is None or not ev.valid:
        what = {'rejected': 'rejected', 'aborted': 'aborted by the safety supervisor',
                'tripped': 'the rig tripped'}.get(
                    ev.status, f'no fit recording after {ev.attempts} attempts')
        print(f'dcmotor hil: cost {ev.cost:g} (penalized, {what}: {ev.reason})',
              file=sys.stderr)
        return 1
    resp = rec.response(args.gains)
    scenario = runner.scenario
    model = simulate(runner.plant, runner.controller_params, [args.gains], scenario)
    model_cost = float(runner.objective.score_response(model)[0])
    mode = 'real time' if args.realtime else 'lockstep'
    gains = dict(zip(('kp', 'ki', 'kd', 'wd'), args.gains))
    print(f'live loop ({runner.rig}, {mode}, {where}): step to {args.setpoint:g} rad/s over '
          f'{args.horizon:g} s, ' + ' '.join(f'{k}={v:g}' for k, v in gains.items()))
    print(f'  cost {args.fitness:<14} {_cost_text(runner.objective, ev.cost, resp)} '
          f'(model: {_cost_text(runner.objective, model_cost, model)})')
    metrics = metrics_of(resp)
    print(format_metrics({k: [v] for k, v in metrics.items()}))
    if args.json:
        import numpy as np
        doc = response_json(resp, {k: np.array([v]) for k, v in metrics.items()}, gains)
        # The rest of the controller, so that dcmotor identify can simulate the run again.
        doc['controller'] = dataclasses.asdict(runner.controller_params)
        write_json(args.json, doc)
        print(f'wrote {args.json}', file=sys.stderr)
    return 0
