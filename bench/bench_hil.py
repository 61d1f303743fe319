# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Benchmark of the live HIL loop (prints figures; never asserts a time).

All in one run on this machine, for each executor of rclpy 7.1 (``events``: the
EventsExecutor, ``single``: the SingleThreadedExecutor), nodes as separate processes:

- real time: achieved tick rate of ``motor/velocity`` (from the publisher's source timestamps),
  tick-period jitter p50/p99/max, controller latency (publish of a measurement to publish of its
  command) p50/p99, CPU % of each node;
- lockstep: simulated ticks per second, and the raw two-process rclpy ping-pong (Float64 echo,
  same QoS and executor) as the physical limit; their ratio;
- with ``--cli-tries N``: ``dcmotor hil --gains <paper ITAE gains> --realtime --horizon 0.5``
  run N times, the ITAE of each live recording against the model's, as |live - model| / model
  (a quiet machine measured 0.02-0.49 %; a window cut one tick off moves it by 0.8 %).

Effects on vs off: the real-time rate, jitter and the lockstep throughput are measured again with
every effect of docs/rigs.md on (``config/rigs/laggy.yaml`` plus the friction and heating of
``config/rigs/sticky.yaml`` and an armed trip: ``bench_simulate.every_effect``); goal: no
measurable cost (>= 995 Hz and p99 jitter <= 1 ms still).

Under load: ``--load N`` runs N CPU-bound processes beside the real-time rig, and the
scheduling flags (``--rt-priority P``, ``--cpu LIST``, ``--lock-memory``: both nodes'
``realtime_priority``, ``cpu_affinity``, ``lock_memory``) set the rig's scheduling; the run then
measures lockstep and ping-pong idle (EventsExecutor), and the real-time rig beside the load
twice, as configured and at normal priority.  Its ``--json`` has the configured run's
``rate_hz``, ``jitter_p99_ms``, ``jitter_max_ms``, ``latency_p99_ms`` and ``overruns`` (the
simulator's count over the window) at the top level and the other run's under
``without_priority``.  Goals there: rate >= 999 Hz, jitter p99 <= 0.2 ms and max <= 1 ms over
60 s, 0 overruns, latency p99 <= 0.3 ms.

``python bench/bench_hil.py [--json] [--seconds S] [--cli-tries N [--cli-only]]
[--load N] [--rt-priority P] [--cpu LIST] [--lock-memory]``;
``--json`` prints ``rate_hz``, ``jitter_p99_ms``, ``latency_p99_ms``, ``lockstep_ticks_per_s``,
``pingpong_per_s``, ``lockstep_ratio`` of the better executor (and everything under
``executors``), and ``cli_realtime_itae_gaps`` with ``--cli-tries``.
Goals: >= 995 Hz, p99 jitter <= 1 ms, lockstep >= 50 % of ping-pong (>= 3x real time).
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
import yaml

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

import rclpy  # noqa: E402
from rclpy.node import Node  # noqa: E402

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402

from dcmotor_ros.commands._args import (add_scheduling_arguments,  # noqa: E402
                                        scheduling_overrides)
from dcmotor_ros.hil.supervisor import exit_code, handle_signals  # noqa: E402
from dcmotor_ros.hil.supervisor import parameter_args, Signalled  # noqa: E402
from dcmotor_ros.blas import limit_blas_threads  # noqa: E402
from dcmotor_ros.ros import realtime  # noqa: E402
from dcmotor_ros.ros.qos import COMMAND_QOS, COMMAND_SUB_QOS, recorder_qos  # noqa: E402
from dcmotor_ros.ros.runtime import configure_middleware, make_executor  # noqa: E402
from dcmotor_ros.ros.lifetime import PARENT_ENV  # noqa: E402
from dcmotor_ros.ros.session import Session  # noqa: E402
from dcmotor_ros.testing.nodes import NodeProcess  # noqa: E402
from dcmotor_ros.testing.session import join_domain  # noqa: E402

from bench_simulate import every_effect  # noqa: E402

EXECUTORS = ('events', 'single')
#: Nice value of this process (the probe) while ``--load`` hogs run (theirs is 0).
PROBE_NICE = -10
PERIOD_NS = 1_000_000


def _isolate() -> None:
    """Use the domain ROS_DOMAIN_ID names, else a free one of this run's own; localhost only."""
    given = os.environ.get('ROS_DOMAIN_ID')
    join_domain(int(given) if given else None)


def _env(executor: str) -> dict:
    # A child of the benchmark dies with it (dcmotor_ros.ros.lifetime), also when it is killed.
    return dict(os.environ, DCMOTOR_EXECUTOR=executor, PYTHONUNBUFFERED='1',
                **{PARENT_ENV: str(os.getpid())})


def _start(args: list, executor: str) -> NodeProcess:
    return NodeProcess([sys.executable, *args], _env(executor))


def _stop(procs: list) -> None:
    for p in procs:
        p.close()


def _cpu_seconds(pid: int) -> float:
    with open(f'/proc/{pid}/stat') as fh:
        fields = fh.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


class _Probe:
    """Records (source timestamp, value) of topics; spins only inside :meth:`spin_for`."""

    def __init__(self) -> None:
        # The probe takes message info (source timestamps): SingleThreadedExecutor.
        self.session = Session('single')
        self.node = self.session.add_node('bench_probe')

    def record(self, msg_type, topic: str, qos) -> list:
        out: list = []
        self.node.create_subscription(
            msg_type, topic, lambda m, info: out.append((info['source_timestamp'], m)), qos)
        return out

    def spin_until(self, predicate, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                return False
            self.session.spin_once(0.05)
        return True

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.session.spin_once(0.05)

    def close(self) -> None:
        self.session.close()


def _nodes(executor: str, lockstep: bool, params: str | None = None,
           scheduling: dict | None = None) -> list:
    sim = ['-m', 'dcmotor_ros.motor_sim_node', '--ros-args', '-p', 'watchdog_timeout:=1.0']
    if params:
        sim += ['--params-file', params]
    ctrl = ['-m', 'dcmotor_ros.pid_controller_node', '--ros-args', '-p',
            'watchdog_timeout:=1.0']
    if lockstep:
        sim += ['-p', 'mode:=lockstep']
        ctrl += ['-p', 'use_sim_time:=true']
    # The scheduling as dcmotor hil and bringup pass it (-p values of both nodes).
    for argv in (sim, ctrl):
        argv += parameter_args(scheduling or {})
    return [_start(sim, executor), _start(ctrl, executor)]


def _hogs(count: int) -> list:
    """Start ``count`` CPU-bound processes (they die with the benchmark)."""
    return [NodeProcess([sys.executable, '-c', 'while True: pass'],
                        dict(os.environ, **{PARENT_ENV: str(os.getpid())}))
            for _ in range(count)]


def _overruns(probe: '_Probe') -> list:
    """Record the simulator's ``overruns`` count from its /diagnostics statuses."""
    out: list = []

    def on_status(msg, info) -> None:
        for status in msg.status:
            if status.name.startswith('motor_sim'):
                values = {kv.key: kv.value for kv in status.values}
                if 'overruns' in values:
                    out.append((info['source_timestamp'], int(values['overruns'])))
    probe.node.create_subscription(DiagnosticArray, '/diagnostics', on_status,
                                   recorder_qos(depth=100, latched=False))
    return out


def _setpoint(probe: _Probe) -> None:
    pub = probe.node.create_publisher(Float64, 'setpoint', COMMAND_QOS)
    if not probe.spin_until(lambda: pub.get_subscription_count() > 0, 60.0):
        raise RuntimeError('the controller did not start')
    pub.publish(Float64(data=36.652))


def _percentile(a: np.ndarray, q: float) -> float:
    """Return the q-th percentile of ``a``, NaN when ``a`` is empty (no sample matched)."""
    return float(np.percentile(a, q)) if a.size else float('nan')


def bench_realtime(executor: str, seconds: float, params: str | None = None,
                   scheduling: dict | None = None) -> dict:
    """
    Real-time loop: rate, jitter, latency, overruns, CPU.

    ``params``: the simulator's file; ``scheduling``: both nodes' scheduling parameters.
    """
    procs = _nodes(executor, lockstep=False, params=params, scheduling=scheduling)
    probe = _Probe()
    try:
        overruns = _overruns(probe)
        # Room for every sample of the window and more: a probe that falls behind must not
        # lose samples (a lost sample would read as a late tick).
        depth = max(50000, int(3 * seconds * 1000))
        vel = probe.record(Float64, 'motor/velocity', recorder_qos(depth=depth, latched=False))
        cmd = probe.record(Float64, 'motor/voltage_command',
                           recorder_qos(depth=depth, latched=False))
        _setpoint(probe)
        if not probe.spin_until(lambda: len(cmd) > 500, 60.0):
            raise RuntimeError('no commands from the controller')
        # A status before the window: the overruns of the start-up are not the window's.
        if not probe.spin_until(lambda: overruns, 5.0):
            raise RuntimeError('no /diagnostics status from the simulator')
        cpu0 = [_cpu_seconds(p.proc.pid) for p in procs]
        # The window is a span of publication time (source timestamps: this machine's clock),
        # not a count of messages received: on a loaded machine the probe drains one topic's
        # backlog faster than the other's, and counts would pair different times.
        start, t0 = time.time_ns(), time.monotonic()
        probe.spin_for(seconds)
        wall = time.monotonic() - t0
        end = time.time_ns()
        cpu = [100.0 * (_cpu_seconds(p.proc.pid) - c) / wall for p, c in zip(procs, cpu0)]
        # Drain what was published inside the window, however far behind the probe is.
        if not probe.spin_until(lambda: vel[-1][0] > end and cmd[-1][0] > end, 120.0):
            raise RuntimeError('the probe fell more than 120 s behind the loop (a loaded '
                               'machine): no figures')
        # The simulator's status of every second: its overrun count across the window.
        probe.spin_until(lambda: overruns and overruns[-1][0] > end, 5.0)
        inside = [n for t, n in overruns if t <= end]
        before = [n for t, n in overruns if t < start]
        window_overruns = inside[-1] - before[-1] if inside and before else -1
        v = np.array([t for t, _ in vel], dtype=np.int64)
        c = np.array([t for t, _ in cmd], dtype=np.int64)
        v = v[(v >= start) & (v <= end)]
        c = c[(c >= v[0]) & (c <= v[-1] + PERIOD_NS)]
        periods = np.diff(v)
        jitter = np.abs(periods - PERIOD_NS) / 1e6
        # Each command answers the latest measurement published before it.
        idx = np.searchsorted(v, c, side='right') - 1
        latency = (c - v[idx]) / 1e6
        return {'rate_hz': (len(v) - 1) / ((v[-1] - v[0]) / 1e9),
                'jitter_p50_ms': float(np.percentile(jitter, 50)),
                'jitter_p99_ms': float(np.percentile(jitter, 99)),
                'jitter_max_ms': float(jitter.max()),
                'latency_p50_ms': _percentile(latency, 50),
                'latency_p99_ms': _percentile(latency, 99),
                'overruns': window_overruns,
                'cpu_motor_sim_pct': cpu[0], 'cpu_pid_controller_pct': cpu[1]}
    finally:
        probe.close()
        _stop(procs)


def bench_lockstep(executor: str, seconds: float, params: str | None = None) -> dict:
    """Lockstep loop: simulated ticks per wall second, from /clock."""
    procs = _nodes(executor, lockstep=True, params=params)
    probe = _Probe()
    try:
        clock = probe.record(Clock, '/clock', recorder_qos(depth=1, latched=True))
        if not probe.spin_until(lambda: clock, 60.0):
            raise RuntimeError('the simulator did not start')
        _setpoint(probe)

        def sim_ns():
            return clock[-1][1].clock.sec * 10**9 + clock[-1][1].clock.nanosec

        if not probe.spin_until(lambda: sim_ns() > 0.2e9, 60.0):
            raise RuntimeError('the lockstep loop did not run')
        s0, t0 = sim_ns(), time.monotonic()
        probe.spin_for(seconds)
        ticks = (sim_ns() - s0) / PERIOD_NS
        return {'lockstep_ticks_per_s': ticks / (time.monotonic() - t0)}
    finally:
        probe.close()
        _stop(procs)


def _pingpong_echo() -> None:
    """Process of the ping-pong: echo ``ping`` to ``pong`` until SIGINT."""
    from rclpy.executors import ExternalShutdownException
    configure_middleware()
    rclpy.init()
    node = Node('bench_echo')
    pub = node.create_publisher(Float64, 'pong', COMMAND_QOS)
    node.create_subscription(Float64, 'ping', pub.publish, COMMAND_SUB_QOS)
    executor = make_executor()
    executor.add_node(node)
    try:
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def _pingpong_ping(seconds: float) -> None:
    """Process of the ping-pong: send, wait for the echo, repeat; print round trips per s."""
    configure_middleware()
    rclpy.init()
    node = Node('bench_ping')
    pub = node.create_publisher(Float64, 'ping', COMMAND_QOS)
    state = {'n': 0, 't0': None, 'rate': None}

    def on_pong(msg):
        state['n'] += 1
        if state['n'] == 200:
            state['t0'] = time.perf_counter()
        elif state['t0'] is not None and time.perf_counter() - state['t0'] > seconds:
            state['rate'] = (state['n'] - 200) / (time.perf_counter() - state['t0'])
            return
        pub.publish(msg)

    node.create_subscription(Float64, 'pong', on_pong, COMMAND_SUB_QOS)
    executor = make_executor()
    executor.add_node(node)
    deadline = time.monotonic() + 60.0
    while not (pub.get_subscription_count() and node.count_publishers('pong')):
        executor.spin_once(timeout_sec=0.05)
        if time.monotonic() > deadline:
            raise SystemExit('the echo did not start')
    pub.publish(Float64(data=0.0))
    while state['rate'] is None and time.monotonic() < deadline + seconds + 60:
        executor.spin_once(timeout_sec=0.1)
    print(json.dumps({'pingpong_per_s': state['rate']}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


def bench_pingpong(executor: str, seconds: float) -> dict:
    """Raw two-process Float64 echo with the nodes' QoS, middleware settings and executor."""
    echo = _start([__file__, '--role', 'echo'], executor)
    try:
        out = subprocess.run([sys.executable, __file__, '--role', 'ping', '--seconds',
                              str(seconds)], env=_env(executor), cwd=REPO, capture_output=True,
                             text=True, timeout=180)
        return json.loads(out.stdout.strip().splitlines()[-1])
    finally:
        _stop([echo])


def bench_cli_realtime(tries: int) -> list:
    """``dcmotor hil --gains --realtime``: relative ITAE gap to the model, one per try."""
    import tempfile

    from dcmotor_ros.core.config import ControllerParams, PAPER_GAINS, PlantParams
    from dcmotor_ros.core.objective import Objective
    from dcmotor_ros.core.simulate import Scenario, simulate

    gains = PAPER_GAINS['itae']
    model = simulate(PlantParams(), ControllerParams(), np.array([gains]), Scenario(horizon=0.5))
    itae_model = float(Objective.parse('itae').score_response(model)[0])
    main = 'import sys; from dcmotor_ros.cli import main; sys.exit(main())'
    gaps = []
    with tempfile.TemporaryDirectory(prefix='bench_hil_') as tmp:
        for attempt in range(tries):
            path = os.path.join(tmp, f'live{attempt}.json')
            subprocess.run([sys.executable, '-c', main, 'hil', '--gains', *map(str, gains),
                            '--realtime', '--horizon', '0.5', '--json', path, '--out',
                            os.path.join(tmp, f'rt{attempt}')], env=_env('single'), cwd=REPO,
                           capture_output=True, check=True, timeout=600)
            with open(path, encoding='utf-8') as fh:
                live = json.load(fh)
            gaps.append(abs(live['metrics']['itae'] - itae_model) / itae_model)
    return gaps


def _print_gaps(gaps: list) -> None:
    load = os.getloadavg()[0]
    print('dcmotor hil --gains --realtime: ITAE gap to the model '
          + ' '.join(f'{100 * g:.2f} %' for g in gaps)
          + f' (min {100 * min(gaps):.2f} %; load average {load:.2f})')


def _print_realtime(label: str, r: dict) -> None:
    print(f'  {label:<22} rate {r["rate_hz"]:7.1f} Hz   jitter p50/p99/max '
          f'{r["jitter_p50_ms"]:.3f}/{r["jitter_p99_ms"]:.3f}/{r["jitter_max_ms"]:.3f} ms   '
          f'latency p50/p99 {r["latency_p50_ms"]:.3f}/{r["latency_p99_ms"]:.3f} ms   '
          f'overruns {r["overruns"]}   CPU {r["cpu_motor_sim_pct"]:.0f} % / '
          f'{r["cpu_pid_controller_pct"]:.0f} %')


def _configured(args: argparse.Namespace, scheduling: dict) -> int:
    """
    Measure the real-time rig beside ``--load`` CPU hogs, with the scheduling and without it.

    Lockstep and ping-pong are measured first, idle (their goals are idle figures), with the
    default executor; then the hogs start, and the real-time rig runs once as configured and
    once at normal priority, the same load beside both; the probe runs at nice
    :data:`PROBE_NICE` then.
    """
    executor = 'events'
    limit_blas_threads()  # no BLAS worker threads to livelock with at FIFO priority
    idle = bench_lockstep(executor, args.seconds)
    idle.update(bench_pingpong(executor, args.seconds))
    idle['lockstep_ratio'] = idle['lockstep_ticks_per_s'] / idle['pingpong_per_s']
    # The probe is the measuring instrument: at nice 0 beside the hogs it gets a third of what
    # the nodes leave and falls minutes behind a 60 s window.  It runs one step below the
    # nodes: SCHED_FIFO 1 while they run at a priority, nice PROBE_NICE while they do not.
    if args.load:
        try:
            os.setpriority(os.PRIO_PROCESS, 0, PROBE_NICE)
        except PermissionError:
            print(f'bench_hil: nice {PROBE_NICE} refused: the probe may fall behind',
                  file=sys.stderr)
    hogs = _hogs(args.load)
    try:
        load = os.getloadavg()
        probe_fifo = args.load and scheduling.get('realtime_priority', 0) > 1
        if probe_fifo:
            for line in realtime.apply(1, (), False).warnings:
                print(f'bench_hil: {line}', file=sys.stderr)
        configured = bench_realtime(executor, args.seconds, scheduling=scheduling)
        if probe_fifo:
            realtime.apply_normal()
        without = bench_realtime(executor, args.seconds) if scheduling else None
    finally:
        _stop(hogs)
    if args.json:
        keys = ('rate_hz', 'jitter_p50_ms', 'jitter_p99_ms', 'jitter_max_ms', 'latency_p50_ms',
                'latency_p99_ms', 'overruns', 'cpu_motor_sim_pct', 'cpu_pid_controller_pct')
        out = {**{k: configured[k] for k in keys}, **idle, 'load': args.load,
               'scheduling': scheduling, 'executor': executor, 'seconds': args.seconds}
        if without is not None:
            out['without_priority'] = {k: without[k] for k in keys}
        print(json.dumps(out, indent=2))
        return 0
    print(f'bench_hil: {os.cpu_count()} CPUs, {args.load} CPU hog(s) beside the rig (load '
          f'average {load[0]:.2f} as the runs began); window {args.seconds:g} s; executor '
          f'{executor}')
    print(f'  lockstep (idle)        {idle["lockstep_ticks_per_s"]:.0f} ticks/s '
          f'({idle["lockstep_ticks_per_s"] / 1000:.2f}x real time)   ping-pong '
          f'{idle["pingpong_per_s"]:.0f}/s   ratio {idle["lockstep_ratio"]:.2f}')
    _print_realtime(', '.join(f'{k} {v}' for k, v in scheduling.items()) or 'normal priority',
                    configured)
    if without is not None:
        _print_realtime('without the scheduling', without)
    print('  goals under load with the priority: rate >= 999 Hz, jitter p99 <= 0.2 ms and '
          'max <= 1 ms, 0 overruns, latency p99 <= 0.3 ms')
    return 0


def main() -> int:
    """Run every measurement for every executor and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--json', action='store_true', help='print one JSON object')
    parser.add_argument('--seconds', type=float, default=5.0, help='window of each measure')
    parser.add_argument('--cli-tries', type=int, default=0, metavar='N',
                        help='also run dcmotor hil --gains --realtime N times (ITAE gap)')
    parser.add_argument('--cli-only', action='store_true',
                        help='only the --cli-tries runs, not the executor measurements')
    parser.add_argument('--load', type=int, default=0, metavar='N',
                        help='run N CPU-bound processes beside the real-time rig, and measure '
                        'it with the scheduling of --rt-priority/--cpu/--lock-memory and '
                        'without (the lockstep and ping-pong figures stay idle)')
    add_scheduling_arguments(parser)
    parser.add_argument('--role', choices=('echo', 'ping'), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role == 'echo':
        _pingpong_echo()
        return 0
    if args.role == 'ping':
        _pingpong_ping(args.seconds)
        return 0
    _isolate()
    configure_middleware()
    if args.cli_only:
        gaps = bench_cli_realtime(max(args.cli_tries, 1))
        if args.json:
            print(json.dumps({'cli_realtime_itae_gaps': gaps}, indent=2))
        else:
            _print_gaps(gaps)
        return 0
    scheduling = scheduling_overrides(args, real_time=True)
    if args.load or scheduling:
        return _configured(args, scheduling)
    results = {}
    with tempfile.NamedTemporaryFile('w', suffix='.yaml', prefix='every_effect_') as fh:
        yaml.safe_dump({'/**/motor_sim': {'ros__parameters': every_effect()}}, fh)
        fh.flush()
        for executor in EXECUTORS:
            r = bench_realtime(executor, args.seconds)
            r.update(bench_lockstep(executor, args.seconds))
            r.update(bench_pingpong(executor, args.seconds))
            r['lockstep_ratio'] = r['lockstep_ticks_per_s'] / r['pingpong_per_s']
            on = bench_realtime(executor, args.seconds, fh.name)
            on.update(bench_lockstep(executor, args.seconds, fh.name))
            r['effects'] = on
            results[executor] = r
    best = max(EXECUTORS, key=lambda e: results[e]['lockstep_ticks_per_s'])
    keys = ('rate_hz', 'jitter_p99_ms', 'latency_p99_ms', 'lockstep_ticks_per_s',
            'pingpong_per_s', 'lockstep_ratio')
    gaps = bench_cli_realtime(args.cli_tries) if args.cli_tries > 0 else None
    if args.json:
        extra = {} if gaps is None else {'cli_realtime_itae_gaps': gaps}
        effects = {f'effects_{k}': results[best]['effects'][k]
                   for k in ('rate_hz', 'jitter_p99_ms', 'lockstep_ticks_per_s')}
        print(json.dumps({**{k: results[best][k] for k in keys}, **effects, 'executor': best,
                          'executors': results, **extra}, indent=2))
        return 0
    load = os.getloadavg()
    print(f'bench_hil: {os.cpu_count()} CPUs, load average {load[0]:.2f} {load[1]:.2f} '
          f'{load[2]:.2f}; window {args.seconds:g} s per measure')
    for executor, r in results.items():
        print(f'\n[{executor}]')
        print(f'  real time   rate {r["rate_hz"]:8.1f} Hz (goal >= 995)   jitter p50/p99/max '
              f'{r["jitter_p50_ms"]:.3f}/{r["jitter_p99_ms"]:.3f}/{r["jitter_max_ms"]:.3f} ms '
              f'(goal p99 <= 1)')
        print(f'              latency p50/p99 {r["latency_p50_ms"]:.3f}/'
              f'{r["latency_p99_ms"]:.3f} ms   CPU motor_sim {r["cpu_motor_sim_pct"]:.0f} %  '
              f'pid_controller {r["cpu_pid_controller_pct"]:.0f} %')
        print(f'  lockstep    {r["lockstep_ticks_per_s"]:8.0f} ticks/s '
              f'({r["lockstep_ticks_per_s"] / 1000:.2f}x real time, goal >= 3x)   ping-pong '
              f'{r["pingpong_per_s"]:.0f}/s   ratio {r["lockstep_ratio"]:.2f} (goal >= 0.5)')
        e = r['effects']
        print(f'  effects on  rate {e["rate_hz"]:8.1f} Hz   jitter p50/p99/max '
              f'{e["jitter_p50_ms"]:.3f}/{e["jitter_p99_ms"]:.3f}/{e["jitter_max_ms"]:.3f} ms   '
              f'CPU motor_sim {e["cpu_motor_sim_pct"]:.0f} %   lockstep '
              f'{e["lockstep_ticks_per_s"]:.0f} ticks/s '
              f'({e["lockstep_ticks_per_s"] / r["lockstep_ticks_per_s"]:.2f} of effects off)')
    print(f'\nbetter executor (lockstep throughput): {best}')
    if gaps is not None:
        _print_gaps(gaps)
    return 0


if __name__ == '__main__':
    try:
        with handle_signals():  # SIGTERM too unwinds the finally blocks (temporary files, rigs)
            code = main()
    except Signalled as exc:
        code = exit_code(exc)
    sys.exit(code)
