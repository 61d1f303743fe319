# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Benchmark of a long real-time run: memory and missed ticks over minutes (prints, never asserts).

    python bench/bench_soak.py [--minutes M] [--every S] [--step S]
        [--rt-priority P] [--cpu LIST] [--lock-memory] [--json]

A ``motor_sim`` + ``pid_controller`` rig in real time at its defaults, as separate processes,
for M minutes (default 30), the setpoint a square wave between the default setpoint and 0
(half-period ``--step`` s, default 5), so the loop keeps doing real work.  Every S seconds
(default 30) from the first commands on, a sample: each node's resident set (VmRSS and its
anonymous part RssAnon, from /proc/PID/status) and the latest statuses the nodes publish on
``/diagnostics`` (the simulator's ``tick``, ``overruns``, ``ticks_without_command``,
``commands_received``, ``watchdog_trips``; the controller's ``ticks`` and ``faults``).
The scheduling flags are those of ``dcmotor bringup`` (both nodes' ``realtime_priority``,
``cpu_affinity``, ``lock_memory``; docs/nodes.md); without them the nodes run at normal priority.

The summary, per node: RSS at 1 min and at the end, the growth after the first minute in MB per
hour, both as (end - 1 min) / time and as the least-squares slope over the samples from 1 min
on (one late page fault moves the first, not the second).  The first minute ends no earlier
than the simulator's tick ``WRITER_DEPTH``: until then the middleware fills the histories of
the writers (their kept samples, :mod:`dcmotor_ros.ros.qos`), 5 s at 1 kHz, longer on a machine
too loaded for the loop's rate.  Counted from the first sample: the simulator's overruns, its
ticks without a command (commands lost) and watchdog trips.
Goal: growth <= 1 MB per hour per node and 0 overruns over 30 minutes on an idle machine.
``--json`` prints one object: ``samples``, ``nodes`` (per node ``rss_1min_mb``, ``rss_end_mb``,
``rss_growth_mb_per_h``, ``rss_slope_mb_per_h`` and the same of RssAnon, ``anon_*``),
``overruns``, ``commands_lost``, ``watchdog_trips``, ``ticks``, ``commands_received``,
``controller_ticks``, ``controller_faults``, ``seconds``, ``scheduling`` (the parameters the flags
set), ``load_average`` (at the start and at the end).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402

from dcmotor_ros.commands._args import (add_scheduling_arguments,  # noqa: E402
                                        scheduling_overrides)
from dcmotor_ros.core.simulate import DEFAULT_SETPOINT  # noqa: E402
from dcmotor_ros.hil.supervisor import parameter_args  # noqa: E402
from dcmotor_ros.ros import diagnostics  # noqa: E402
from dcmotor_ros.ros.qos import COMMAND_QOS, recorder_qos, WRITER_DEPTH  # noqa: E402
from dcmotor_ros.testing.nodes import NodeProcess, Probe, START_TIMEOUT  # noqa: E402
from dcmotor_ros.testing.session import join_domain  # noqa: E402

NODES = ('motor_sim', 'pid_controller')
#: Samples before this many seconds are the start-up (imports, caches, DDS discovery), and so
#: are those before the simulator's tick WRITER_DEPTH (its writers' histories filling).
SETTLE_S = 60.0
_MB = 1024.0 * 1024.0


def _isolate() -> None:
    """Use the domain ROS_DOMAIN_ID names, else a free one of this run's own; localhost only."""
    given = os.environ.get('ROS_DOMAIN_ID')
    join_domain(int(given) if given else None)


def memory(pid: int) -> dict:
    """Return ``rss`` and ``anon`` (VmRSS, RssAnon) of process ``pid``, in MB."""
    out = {}
    with open(f'/proc/{pid}/status', encoding='ascii') as fh:
        for line in fh:
            key, _, value = line.partition(':')
            if key in ('VmRSS', 'RssAnon'):
                out['rss' if key == 'VmRSS' else 'anon'] = int(value.split()[0]) * 1024 / _MB
    return out


def slope_per_hour(t: list, y: list) -> float:
    """Least-squares slope of ``y`` over ``t`` (s), per hour; NaN with fewer than 2 points."""
    if len(t) < 2:
        return float('nan')
    mt, my = sum(t) / len(t), sum(y) / len(y)
    var = sum((a - mt) ** 2 for a in t)
    cov = sum((a - mt) * (b - my) for a, b in zip(t, y))
    return 3600.0 * cov / var if var > 0 else float('nan')


class _Statuses:
    """The latest /diagnostics status of each node of the rig, by the node's full name."""

    def __init__(self, probe: Probe) -> None:
        self.latest: dict = {}
        probe.node.create_subscription(DiagnosticArray, diagnostics.TOPIC, self._on,
                                       recorder_qos(depth=10, latched=False))

    def _on(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            self.latest[values.get('node', '')] = values

    def values(self, node: str) -> dict:
        return self.latest.get(f'/{node}', {})


def _sample(t: float, procs: dict, statuses: _Statuses) -> dict:
    sim, ctrl = statuses.values('motor_sim'), statuses.values('pid_controller')
    row = {'t_s': t, 'load_average': os.getloadavg()[0]}
    for name, proc in procs.items():
        if proc.proc.poll() is not None:
            raise RuntimeError(f'{name} ended (rc {proc.proc.returncode}):\n{proc.output()}')
        mem = memory(proc.proc.pid)
        row[f'{name}_rss_mb'], row[f'{name}_anon_mb'] = mem['rss'], mem['anon']
    for key in ('tick', 'overruns', 'ticks_without_command', 'commands_received',
                'watchdog_trips'):
        row[key] = int(sim[key])
    row['controller_ticks'], row['controller_faults'] = int(ctrl['ticks']), int(ctrl['faults'])
    return row


def _print_row(row: dict, header: bool) -> None:
    if header:
        print(f'{"t s":>6} {"motor_sim RSS/anon MB":>22} {"pid_controller RSS/anon MB":>27} '
              f'{"tick":>9} {"overruns":>8} {"no command":>10} {"commands":>9} '
              f'{"ctrl ticks":>10} {"load":>5}')
    print(f'{row["t_s"]:6.0f} {row["motor_sim_rss_mb"]:13.2f}/{row["motor_sim_anon_mb"]:<8.2f} '
          f'{row["pid_controller_rss_mb"]:18.2f}/{row["pid_controller_anon_mb"]:<8.2f} '
          f'{row["tick"]:9d} {row["overruns"]:8d} {row["ticks_without_command"]:10d} '
          f'{row["commands_received"]:9d} {row["controller_ticks"]:10d} '
          f'{row["load_average"]:5.2f}', flush=True)


def _growth(samples: list, key: str) -> dict:
    """RSS of ``key`` at 1 min and at the end; growth after 1 min, MB/h (two ways)."""
    late = [s for s in samples if s['t_s'] >= SETTLE_S and s['tick'] >= WRITER_DEPTH]
    first = late[0] if late else samples[-1]
    last = samples[-1]
    span = last['t_s'] - first['t_s']
    return {'1min_mb': first[key], 'end_mb': last[key],
            'growth_mb_per_h': 3600.0 * (last[key] - first[key]) / span if span > 0
            else float('nan'),
            'slope_mb_per_h': slope_per_hour([s['t_s'] for s in late], [s[key] for s in late])}


def summary(samples: list) -> dict:
    """Return the figures of the module docstring, from the samples."""
    nodes = {}
    for name in NODES:
        rss, anon = _growth(samples, f'{name}_rss_mb'), _growth(samples, f'{name}_anon_mb')
        nodes[name] = {f'rss_{k}': v for k, v in rss.items()}
        nodes[name].update({f'anon_{k}': v for k, v in anon.items()})
    first, last = samples[0], samples[-1]
    delta = {k: last[k] - first[k] for k in ('overruns', 'ticks_without_command',
                                             'watchdog_trips', 'tick', 'commands_received',
                                             'controller_ticks')}
    return {'nodes': nodes, 'overruns': delta['overruns'],
            'commands_lost': delta['ticks_without_command'],
            'watchdog_trips': delta['watchdog_trips'], 'ticks': delta['tick'],
            'commands_received': delta['commands_received'],
            'controller_ticks': delta['controller_ticks'],
            'controller_faults': last['controller_faults'],
            'seconds': last['t_s'] - first['t_s']}


def _fmt(value: float) -> str:
    return 'n/a' if math.isnan(value) else f'{value:+.2f}'


def run(minutes: float, every: float, step: float, quiet: bool,
        scheduling: dict | None = None) -> dict:
    """Run the rig for ``minutes`` (both nodes with ``scheduling``); return the samples."""
    env = dict(os.environ)
    procs = {name: NodeProcess(name, env, parameter_args(scheduling or {})) for name in NODES}
    probe = Probe('bench_soak')
    samples: list = []
    try:
        statuses = _Statuses(probe)
        setpoint = probe.node.create_publisher(Float64, 'setpoint', COMMAND_QOS)
        probe.wait(lambda: setpoint.get_subscription_count() > 0, 'the controller subscribing',
                   START_TIMEOUT, alive=procs['motor_sim'])
        setpoint.publish(Float64(data=DEFAULT_SETPOINT))
        probe.wait(lambda: int(statuses.values('motor_sim').get('commands_received', 0)) > 0
                   and statuses.values('pid_controller'), 'the loop running', START_TIMEOUT,
                   alive=procs['motor_sim'])
        start = time.monotonic()
        end = start + 60.0 * minutes
        level, next_step, next_sample = 1, start + step, start
        while True:
            now = time.monotonic()
            if now >= next_step:
                level = 1 - level
                setpoint.publish(Float64(data=DEFAULT_SETPOINT * level))
                next_step += step
            if now >= next_sample:
                samples.append(_sample(now - start, procs, statuses))
                if not quiet:
                    _print_row(samples[-1], len(samples) == 1)
                if now >= end:
                    break
                next_sample = min(next_sample + every, end)
            probe.spin(min(0.05, max(0.0, min(next_step, next_sample) - time.monotonic())))
    finally:
        probe.close()
        for p in procs.values():
            p.close()
    return {'samples': samples, **summary(samples)}


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print its figures."""
    p = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    p.add_argument('--minutes', type=float, default=30.0, help='length of the run (30)')
    p.add_argument('--every', type=float, default=30.0, help='seconds between samples (30)')
    p.add_argument('--step', type=float, default=5.0,
                   help='half-period of the setpoint square wave, s (5)')
    p.add_argument('--json', action='store_true', help='print one JSON object')
    add_scheduling_arguments(p)
    a = p.parse_args(argv)
    if a.minutes <= 0 or a.every <= 0 or a.step <= 0:
        p.error('--minutes, --every and --step must be > 0')
    scheduling = scheduling_overrides(a, real_time=True)
    _isolate()
    load = os.getloadavg()
    if not a.json:
        print(f'bench_soak: {os.cpu_count()} CPUs, load average {load[0]:.2f} {load[1]:.2f} '
              f'{load[2]:.2f}; {a.minutes:g} min, a sample every {a.every:g} s; '
              f'{", ".join(f"{k} {v}" for k, v in scheduling.items()) or "normal priority"}',
              flush=True)
    out = run(a.minutes, a.every, a.step, a.json, scheduling)
    out.update({'minutes': a.minutes, 'every_s': a.every, 'step_s': a.step,
                'scheduling': scheduling,
                'load_average': [load, os.getloadavg()]})
    if a.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f'\nafter {out["seconds"]:.0f} s (growth from the first sample at or after '
          f'{SETTLE_S:g} s and tick {WRITER_DEPTH}; load average at the end '
          f'{os.getloadavg()[0]:.2f}):')
    for name, n in out['nodes'].items():
        print(f'  {name:15s} RSS {n["rss_1min_mb"]:.2f} -> {n["rss_end_mb"]:.2f} MB: '
              f'{_fmt(n["rss_growth_mb_per_h"])} MB/h end - 1 min, '
              f'{_fmt(n["rss_slope_mb_per_h"])} MB/h slope (RssAnon '
              f'{_fmt(n["anon_growth_mb_per_h"])} / {_fmt(n["anon_slope_mb_per_h"])}); '
              'goal <= 1 MB/h')
    print(f'  motor_sim       {out["ticks"]} ticks, overruns {out["overruns"]} (goal 0), '
          f'commands lost (ticks without a command) {out["commands_lost"]}, watchdog trips '
          f'{out["watchdog_trips"]}; pid_controller {out["controller_ticks"]} ticks, '
          f'faults {out["controller_faults"]}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
