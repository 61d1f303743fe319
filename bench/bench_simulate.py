# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Per-evaluation cost of the batch simulator against python-control, measured in one run.

The workload is the GA's: N random gain vectors in the paper's initial ranges (Table 2: kp in
[0, 10], ki in [0, 100], kd in [0, 10], wd in [1, 50]), the paper's step (1 V command) over a 2 s
horizon at 1 kHz, so saturation of the current reference is active for most individuals.

The peer is python-control's ``forced_response`` of the same closed loop, one individual at a
time: the plant of Table 3 (``control.interconnect`` of its transfer functions, discretized with
``control.c2d(..., 'zoh')``) closed by the documented controller equations as discrete-time
transfer functions.  The peer is linear (it has no clip), so it does less than the simulator;
an unsaturated step checks that both compute the same closed loop.  Two peer figures are given:
the closed loops pre-built (only ``forced_response`` timed), and building each closed loop too.

Effects on vs off: the same workload on a rig with every effect of docs/rigs.md on
(``config/rigs/laggy.yaml`` plus the friction and heating of ``config/rigs/sticky.yaml`` and an
armed overcurrent trip), per-evaluation cost and its ratio to the ideal drive's.

Usage: ``python bench/bench_simulate.py [--json] [--repeat R] [--peer-max M] [--seed S]``.
Benchmarks print; they never assert a time.
"""

import argparse
import json
import math
import os
import platform
import sys
import time

import control as ct
import numpy as np
import yaml

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), os.pardir))

from dcmotor_ros.core.config import ControllerParams, from_mapping, PlantParams  # noqa: E402
from dcmotor_ros.core.plant import DiscretePlant  # noqa: E402
from dcmotor_ros.core.simulate import Scenario, simulate  # noqa: E402

RIGS = os.path.join(os.path.dirname(os.path.abspath(__file__)), os.pardir, 'config', 'rigs')
LOW = np.array([0.0, 0.0, 0.0, 1.0])
HIGH = np.array([10.0, 100.0, 10.0, 50.0])


def table3_plant(p: PlantParams) -> ct.StateSpace:
    """Return the drive of Table 3, discretized at ``p.dt``; inputs u, tl; outputs wm, im, w."""
    blocks = [
        ct.tf([p.converter_gain], [p.converter_time_constant, 1.0], inputs='u', outputs='vc'),
        ct.summing_junction(inputs=['vc', '-eb'], output='va'),
        ct.tf([1.0 / p.armature_resistance], [p.armature_time_constant, 1.0], inputs='va',
              outputs='ia'),
        ct.tf([p.motor_constant], [1.0], inputs='ia', outputs='te'),
        ct.summing_junction(inputs=['te', '-tl'], output='tn'),
        ct.tf([1.0], [p.inertia, p.viscous_friction], inputs='tn', outputs='w'),
        ct.tf([p.motor_constant], [1.0], inputs='w', outputs='eb'),
        ct.tf([1.0], [p.current_sensor_time_constant, 1.0], inputs='ia', outputs='im'),
        ct.tf([1.0], [p.tacho_time_constant, 1.0], inputs='w', outputs='wm'),
    ]
    plant = ct.interconnect(blocks, inplist=['u', 'tl'], outlist=['wm', 'im', 'w'],
                            inputs=['u', 'tl'], outputs=['wm', 'im', 'w'])
    return ct.c2d(plant, p.dt, method='zoh', inputs=['u', 'tl'], outputs=['wm', 'im', 'w'],
                  name='plant')


def closed_loop(plant: ct.StateSpace, c: ControllerParams, gains) -> ct.StateSpace:
    """
    Close the loop with the documented controller (no clip), derivative on the error.

    Velocity PID on the tacho-volt error ``Kt (r - w_m)``:
    ``kp + ki dt / (z - 1) + kd wd (z - 1) / (z - 1 + alpha)``, ``alpha = 1 - exp(-wd dt)``;
    current PI on ``v - Ks i_m``: ``current_kp + current_ki dt / (z - 1)``.
    """
    kp, ki, kd, wd = gains
    dt = c.dt
    alpha = -math.expm1(-wd * dt)
    pid = (ct.tf([kp], [1.0], dt) + ct.tf([ki * dt], [1.0, -1.0], dt)
           + ct.tf([kd * wd, -kd * wd], [1.0, alpha - 1.0], dt))
    pi = ct.tf([c.current_kp], [1.0], dt) + ct.tf([c.current_ki * dt], [1.0, -1.0], dt)
    blocks = [
        plant,
        ct.summing_junction(inputs=['r', '-wm'], output='dw', dt=dt),
        ct.tf([c.tacho_gain], [1.0], dt, inputs='dw', outputs='e'),
        ct.tf(pid, inputs='e', outputs='v'),
        ct.tf([c.current_sensor_gain], [1.0], dt, inputs='im', outputs='vi'),
        ct.summing_junction(inputs=['v', '-vi'], output='ei', dt=dt),
        ct.tf(pi, inputs='ei', outputs='u'),
    ]
    return ct.interconnect(blocks, inplist=['r', 'tl'], outlist=['wm', 'w', 'im', 'u'],
                           inputs=['r', 'tl'], outputs=['wm', 'w', 'im', 'u'])


def every_effect() -> dict:
    """Return motor_sim parameters with every effect on: laggy.yaml, sticky.yaml, a trip."""
    values: dict = {}
    for rig in ('laggy', 'sticky'):
        with open(os.path.join(RIGS, f'{rig}.yaml'), encoding='utf-8') as fh:
            values.update(yaml.safe_load(fh)['/**/motor_sim']['ros__parameters'])
    values.update(overcurrent_trip=700.0)
    return values


def random_gains(n: int, rng: np.random.Generator) -> np.ndarray:
    """Return n gain vectors uniform in the paper's initial ranges; shape (n, 4)."""
    return LOW + (HIGH - LOW) * rng.random((n, 4))


def inputs(scenario: Scenario, dt: float) -> tuple:
    """Return the time grid and the (2, T) input of the peer: setpoint and load torque."""
    r, tl = scenario.signals(dt)
    return np.arange(r.size) * dt, np.vstack([r, tl])


def time_simulate(plant, c, gains, scenario, repeat: int) -> tuple:
    """Return the per-evaluation costs (s) of ``repeat`` simulate() calls, and the response."""
    runs = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        resp = simulate(plant, c, gains, scenario)
        runs.append(time.perf_counter() - t0)
    return np.array(runs) / gains.shape[0], resp


def time_peer(plant, c, gains, scenario) -> tuple:
    """
    Time python-control on each individual, one at a time.

    Returns per-evaluation costs (s) of forced_response on pre-built closed loops, and of
    building the closed loop plus forced_response, and the peer's outputs (M, 4, T).
    """
    T, U = inputs(scenario, c.dt)
    built = [closed_loop(plant, c, g) for g in gains]
    outputs = []
    t0 = time.perf_counter()
    for sys_cl in built:
        outputs.append(ct.forced_response(sys_cl, T, U).outputs)
    prebuilt = (time.perf_counter() - t0) / len(gains)
    t0 = time.perf_counter()
    for g in gains:
        ct.forced_response(closed_loop(plant, c, g), T, U)
    with_build = (time.perf_counter() - t0) / len(gains)
    return prebuilt, with_build, np.array(outputs)


def cold_compile_seconds() -> float:
    """First simulate() call in a fresh interpreter with an empty numba cache, s."""
    import subprocess
    import tempfile
    code = ('import time; t0 = time.perf_counter()\n'
            'from dcmotor_ros.core.config import PlantParams, ControllerParams\n'
            'from dcmotor_ros.core.simulate import simulate\n'
            't1 = time.perf_counter(); simulate(PlantParams(), ControllerParams())\n'
            'print(time.perf_counter() - t1)\n')
    root = os.path.join(os.path.dirname(os.path.abspath(__file__)), os.pardir)
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache,
                   PYTHONPATH=os.pathsep.join(filter(None, [root,
                                                            os.environ.get('PYTHONPATH')])))
        out = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True,
                             text=True, check=True, timeout=600)
    return float(out.stdout.split()[-1])


def main(argv=None) -> int:
    """Run the benchmark and print a table, or one JSON object with ``--json``."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    ap.add_argument('--json', action='store_true', help='print one JSON object')
    ap.add_argument('--repeat', type=int, default=15, help='simulate() calls per size')
    ap.add_argument('--peer-max', type=int, default=100,
                    help='individuals the peer is timed on at N = 1000 (its cost is per '
                    'individual; all of them at N = 50)')
    ap.add_argument('--seed', type=int, default=2026)
    ap.add_argument('--no-cold', action='store_true',
                    help='skip the cold numba compile measurement (a fresh process)')
    args = ap.parse_args(argv)

    rng = np.random.default_rng(args.seed)
    p, c = PlantParams(), ControllerParams()
    scenario = Scenario(horizon=2.0)

    t0 = time.perf_counter()
    simulate(p, c, random_gains(2, rng), scenario)
    first_call = time.perf_counter() - t0
    cold = None if args.no_cold else cold_compile_seconds()

    plant = table3_plant(p)
    # Warm python-control up, and check that the peer is the same closed loop (no clip active).
    small = Scenario(setpoint=1.0, horizon=2.0)
    T, U = inputs(small, c.dt)
    y = ct.forced_response(closed_loop(plant, c, c.gains), T, U).outputs
    lin = simulate(p, c, None, small)
    agreement = max(float(np.max(np.abs(getattr(lin, f)[0] - y[i])) / np.max(np.abs(y[i])))
                    for i, f in enumerate(('velocity', 'velocity_true', 'current', 'voltage')))

    dplant = DiscretePlant.from_params(p)
    effects = DiscretePlant.from_params(from_mapping(PlantParams, every_effect()))
    results = {}
    for n in (50, 1000):
        gains = random_gains(n, rng)
        # simulate() is timed before and after the (slow) peer, to even out drifts in load.
        before, resp = time_simulate(dplant, c, gains, scenario, (args.repeat + 1) // 2)
        from_params, _ = time_simulate(p, c, gains, scenario, args.repeat)
        m = n if n == 50 else min(n, args.peer_max)
        prebuilt, with_build, peer = time_peer(plant, c, gains[:m], scenario)
        after, _ = time_simulate(dplant, c, gains, scenario, args.repeat // 2)
        runs = np.concatenate([before, after])
        median = float(np.median(runs))
        # Effects on and off, interleaved call by call so that drifts in load hit both alike.
        on, off = [], []
        for _ in range(args.repeat):
            off.append(time_simulate(dplant, c, gains, scenario, 1)[0][0])
            on.append(time_simulate(effects, c, gains, scenario, 1)[0][0])
        diff = np.max(np.abs(resp.velocity[:m] - peer[:, 0]), axis=1)
        saturated = int(np.sum(diff > 1e-6 * np.max(np.abs(peer[:, 0]), axis=1)))
        results[n] = {
            'n': n,
            'per_eval_us': median * 1e6,
            'per_eval_best_us': float(np.min(runs)) * 1e6,
            'per_eval_from_params_us': float(np.median(from_params)) * 1e6,
            'batch_ms': median * n * 1e3,
            'python_control_per_eval_us': prebuilt * 1e6,
            'python_control_with_build_per_eval_us': with_build * 1e6,
            'python_control_individuals_timed': m,
            'speedup': prebuilt / median,
            'speedup_with_build': with_build / median,
            'saturated_fraction': saturated / m,
            'effects_off_per_eval_us': float(np.median(off)) * 1e6,
            'effects_on_per_eval_us': float(np.median(on)) * 1e6,
            'effects_ratio': float(np.median(on) / np.median(off)),
        }

    report = {
        **{k: v for k, v in results[50].items()},
        'n_1000': results[1000],
        'first_call_s': first_call,
        'cold_compile_s': cold,
        'unsaturated_peer_max_rel_diff': agreement,
        'horizon_s': scenario.horizon,
        'rate_hz': p.rate_hz,
        'samples': scenario.samples(p.dt),
        'seed': args.seed,
        'python': platform.python_version(),
        'numpy': np.__version__,
        'control': ct.__version__,
        'cpu_count': os.cpu_count(),
    }
    if args.json:
        print(json.dumps(report))
        return 0
    print(f'simulate() vs python-control {ct.__version__} forced_response: '
          f'{scenario.horizon:g} s at {p.rate_hz:g} Hz ({report["samples"]} samples), paper step, '
          'random gains in the Table 2 ranges')
    print(f'first simulate() call in this process: {first_call * 1e3:.1f} ms (numba cache load '
          'or compile)' + ('' if cold is None else
                           f'; cold compile, empty cache: {cold:.2f} s'))
    print(f'peer check, unsaturated step: max relative difference {agreement:.1e}')
    head = (f'{"N":>5} {"simulate us/eval":>17} {"batch ms":>9} {"python-control us/eval":>23} '
            f'{"speedup":>8} {"+build us/eval":>15} {"speedup":>8} {"from params":>12} '
            f'{"saturated":>10}')
    print(head)
    print('-' * len(head))
    for r in results.values():
        print(f'{r["n"]:>5} {r["per_eval_us"]:>17.1f} {r["batch_ms"]:>9.2f} '
              f'{r["python_control_per_eval_us"]:>23.0f} {r["speedup"]:>7.0f}x '
              f'{r["python_control_with_build_per_eval_us"]:>15.0f} '
              f'{r["speedup_with_build"]:>7.0f}x {r["per_eval_from_params_us"]:>12.1f} '
              f'{r["saturated_fraction"]:>9.0%}')
    print(f'simulate: median of {args.repeat} calls on the pre-discretized plant (as the GA '
          'objective calls it); "from params": simulate(PlantParams, ...), discretizing per call.')
    print(f'python-control: mean over {results[50]["python_control_individuals_timed"]} and '
          f'{results[1000]["python_control_individuals_timed"]} individuals, one at a time, '
          'closed loops pre-built; "+build": interconnect() of each closed loop included.')
    print('saturated: share of those individuals whose response the clip changed (the linear '
          'peer has no clip, so it does less work than the simulator).')
    print('\neffects on vs off (laggy.yaml + sticky friction and heating + armed trip), median '
          f'of {args.repeat} interleaved calls, goal ratio <= 1.5:')
    for r in results.values():
        print(f'{r["n"]:>5} off {r["effects_off_per_eval_us"]:8.1f} us/eval   on '
              f'{r["effects_on_per_eval_us"]:8.1f} us/eval   ratio {r["effects_ratio"]:.2f}')
    load = os.getloadavg()
    print(f'load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} CPUs')
    return 0


if __name__ == '__main__':
    sys.exit(main())
