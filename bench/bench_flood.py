# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Benchmark of a command flood on a live real-time rig (prints figures, asserts none).

    python bench/bench_flood.py [--json] [--floods N] [--seconds S] [--publishers P]

A ``motor_sim`` + ``pid_controller`` rig in real time at its defaults, settled on the default
setpoint; then, N times, P foreign publishers (``dcmotor_ros.testing.nodes.FLOODER``: reliable
writers of ``motor/voltage_command`` sending -5 V as fast as they can) for S seconds, and 6 s of
watching.
The flood of the fault tests: P = 3, S = 5.  Per flood, from the simulator's own 1 Hz
statuses on ``/diagnostics`` (``tick`` against ``steady_time``: the simulator's clock) and a
probe that counts ``motor/velocity``:

- ``sim_rate_hz``: simulated ticks per second of steady time over the flood (the clock keeps
  its rate as far as the machine allows), and ``overruns`` during it;
- ``velocity_per_s_min``: the fewest ``motor/velocity`` samples the probe received in one
  whole second of the flood;
- ``recovered_s``: from the end of the flood (the flooders gone) to the first status that is
  normal again (drive enabled, no foreign publisher, level OK) and stays so for the rest of the
  watch; statuses come every second, so this is an upper bound, and ``null`` when it did not
  recover;
- ``commands_per_tick_after``: commands read per tick over the watch from 1 s after the flood
  (1.0: the controller's command applied every tick), ``ticks_without_command_after``; the same
  over a quiet watch just before the flood (``*_quiet``, with its ``overruns_quiet`` and
  ``abnormal_statuses_quiet``, the statuses that were not normal without any flood): the
  baseline of the rig on this machine at that moment.  On a machine too loaded for the 1 kHz
  loop (a watchdog tripping without a flood) ``recovered_s`` says nothing.

The peer, in the same run: the same rig with the simulator's command reader made reliable by
the standard QoS override (``qos_overrides.<ns>/motor/voltage_command.subscription.
reliability:=reliable``): reliable delivery alone (still 20 samples, still read by the tick, so
without the executor's queue).
``--json`` prints ``{"readers": {"best_effort" | "reliable": [flood, ...]}}``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402

from dcmotor_ros.core.simulate import DEFAULT_SETPOINT  # noqa: E402
from dcmotor_ros.ros import diagnostics  # noqa: E402
from dcmotor_ros.ros.qos import COMMAND_QOS, recorder_qos  # noqa: E402
from dcmotor_ros.testing.nodes import flooders, NodeProcess, Probe, START_TIMEOUT  # noqa: E402
from dcmotor_ros.testing.session import join_domain  # noqa: E402

WATCH = 6.0
READERS = {'best_effort': [], 'reliable': ['reliability:=reliable']}


def _isolate() -> None:
    """Use the domain ROS_DOMAIN_ID names, else a free one of this run's own; localhost only."""
    given = os.environ.get('ROS_DOMAIN_ID')
    join_domain(int(given) if given else None)


def _status(status) -> dict:
    values = {kv.key: kv.value for kv in status.values}
    return {'t': float(values['steady_time']), 'tick': int(values['tick']),
            'overruns': int(values['overruns']), 'normal': (
                values['drive_enabled'] == 'True' and not values['foreign_command_publishers']
                and status.level == diagnostics.OK),
            'commands': int(values['commands_received']),
            'without': int(values['ticks_without_command'])}


def flood_once(probe, ns: str, env: dict, seconds: float, publishers: int) -> dict:
    """Flood the settled rig once; return the figures of the module docstring."""
    sim_statuses = lambda: [_status(s) for _, s in probe.diag  # noqa: E731
                            if s.name == 'motor_sim: drive' and s.hardware_id == ns]
    # The same figures over a quiet watch first: the baseline of this rig on this machine.
    quiet = time.monotonic()
    probe.wait(lambda: sim_statuses() and sim_statuses()[-1]['t'] > quiet + WATCH,
               'the simulator statuses of the quiet watch', START_TIMEOUT, alive=probe.sim)
    base = [s for s in sim_statuses() if s['t'] > quiet + 1.0]
    before = base[-1]
    floods = flooders(f'{ns}/motor/voltage_command', seconds, publishers, env)
    try:
        for f in floods:
            probe.wait(lambda: 'flooding' in f.output() or f.proc.poll() is not None,
                       'a flooder matching the simulator', START_TIMEOUT)
        start = time.monotonic()
        probe.wait(lambda: all(f.proc.poll() is not None for f in floods),
                   'the flooders to finish', START_TIMEOUT + seconds)
        end = time.monotonic()
    finally:
        for f in floods:
            f.close()
    probe.wait(lambda: sim_statuses()[-1]['t'] > end + WATCH,
               'the simulator statuses of the watch', START_TIMEOUT, alive=probe.sim)
    statuses = sim_statuses()
    during = [s for s in statuses if before['t'] < s['t'] <= end]
    after = [s for s in statuses if s['t'] > end]
    last_bad = max((s['t'] for s in after if not s['normal']), default=None)
    recovered = [s['t'] for s in after if last_bad is None or s['t'] > last_bad]
    late = [s for s in after if s['t'] >= end + 1.0]
    first, last = during[0] if during else before, during[-1] if during else before
    arrivals = [t for t in probe.velocity if start <= t < end]
    per_second = [sum(1 for t in arrivals if start + i <= t < start + i + 1)
                  for i in range(int(end - start))]
    return {
        'sim_rate_hz': ((last['tick'] - before['tick']) / (last['t'] - before['t'])
                        if last['t'] > before['t'] else None),
        'overruns': (statuses[-1]['overruns'] if not during else last['overruns'])
        - before['overruns'],
        'velocity_per_s_min': min(per_second) if per_second else None,
        'recovered_s': recovered[0] - end if recovered else None,
        'commands_per_tick_after': ((late[-1]['commands'] - late[0]['commands'])
                                    / (late[-1]['tick'] - late[0]['tick'])
                                    if len(late) > 1 else None),
        'ticks_without_command_after': (late[-1]['without'] - late[0]['without']
                                        if len(late) > 1 else None),
        'commands_per_tick_quiet': ((base[-1]['commands'] - base[0]['commands'])
                                    / (base[-1]['tick'] - base[0]['tick'])),
        'ticks_without_command_quiet': base[-1]['without'] - base[0]['without'],
        'overruns_quiet': base[-1]['overruns'] - base[0]['overruns'],
        'abnormal_statuses_quiet': sum(not s['normal'] for s in base),
        'flood_s': end - start, 'first_status_during': first['t'] - start if during else None}


def run_reader(name: str, overrides: list[str], floods: int, seconds: float,
               publishers: int) -> list[dict]:
    """Bring up a rig whose simulator reads commands ``name``; flood it ``floods`` times."""
    env = dict(os.environ)
    ns = f'/bf_{name}'
    args = ['-r', f'__ns:={ns}']
    for o in overrides:
        args += ['-p', f'qos_overrides.{ns}/motor/voltage_command.subscription.{o}']
    sim = NodeProcess('motor_sim', env, args)
    ctrl = NodeProcess('pid_controller', env, ['-r', f'__ns:={ns}'])
    probe = Probe(f'bench_flood_{name}')
    try:
        probe.sim = sim
        probe.velocity = probe.record(Float64, f'{ns}/motor/velocity',
                                      recorder_qos(depth=1000, latched=False),
                                      field=lambda m: time.monotonic())
        probe.diag = probe.record(DiagnosticArray, '/diagnostics', recorder_qos(latched=False),
                                  field=lambda m: (time.monotonic(), m.status[0]))
        setpoint = probe.node.create_publisher(Float64, f'{ns}/setpoint', COMMAND_QOS)
        probe.wait(lambda: len(probe.velocity) > 0 and setpoint.get_subscription_count() > 0,
                   'the rig running and the controller subscribing', START_TIMEOUT, alive=sim)
        probe.client(f'{ns}/pid_controller')
        setpoint.publish(Float64(data=DEFAULT_SETPOINT))
        results = []
        for i in range(floods):
            r = flood_once(probe, ns, env, seconds, publishers)
            results.append(r)
            print(f'{name:12s} flood {i + 1}: ' + _row(r), flush=True)
        return results
    finally:
        probe.close()
        for p in (sim, ctrl):
            p.close()


def _fmt(value, spec: str) -> str:
    return 'never' if value is None else format(value, spec)


def _row(r: dict) -> str:
    back = 'never' if r['recovered_s'] is None else f'{r["recovered_s"]:.2f} s'
    quiet = (f'quiet {r["commands_per_tick_quiet"]:.3f} commands/tick '
             f'({r["ticks_without_command_quiet"]} ticks without, {r["overruns_quiet"]} '
             f'overruns, {r["abnormal_statuses_quiet"]} statuses not normal)')
    flood = (f'flood: sim clock {_fmt(r["sim_rate_hz"], ".0f")} ticks/s, overruns '
             f'{r["overruns"]}, velocity >= {_fmt(r["velocity_per_s_min"], "d")}/s')
    after = (f'back after {back}; then {_fmt(r["commands_per_tick_after"], ".3f")} '
             f'commands/tick ({_fmt(r["ticks_without_command_after"], "d")} ticks without)')
    return f'{quiet}; {flood}; {after}'


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print its figures."""
    p = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    p.add_argument('--json', action='store_true', help='print one JSON object')
    p.add_argument('--floods', type=int, default=3, help='floods per reader (default 3)')
    p.add_argument('--seconds', type=float, default=5.0, help='length of a flood, s (5)')
    p.add_argument('--publishers', type=int, default=3, help='foreign publishers (3)')
    a = p.parse_args(argv)
    _isolate()
    load = os.getloadavg()
    out = {'readers': {name: run_reader(name, o, a.floods, a.seconds, a.publishers)
                       for name, o in READERS.items()},
           'load_average': load, 'seconds': a.seconds, 'publishers': a.publishers}
    for name, floods in out['readers'].items():
        backs = [r['recovered_s'] for r in floods]
        ok = [b for b in backs if b is not None and b <= 1.0]
        rates = [r['sim_rate_hz'] for r in floods if r['sim_rate_hz'] is not None]
        print(f'{name}: back within 1 s (first normal status) in {len(ok)} of {len(floods)} '
              f'floods; sim clock during the floods median '
              f'{_fmt(statistics.median(rates) if rates else None, ".0f")} ticks/s')
    print(f'load average at start {load[0]:.1f} {load[1]:.1f} {load[2]:.1f}')
    if a.json:
        print(json.dumps(out))
    return 0


if __name__ == '__main__':
    sys.exit(main())
