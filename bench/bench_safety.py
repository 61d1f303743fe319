# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Whether the drive stays within its current limit, whatever the gains.

Part (a), model only: the peak armature current ``|i_a|`` (the true current, at the samples)
divided by the controller's ``current_limit``, on the paper's step (36.652 rad/s, 2 s), for
``--samples`` random gain sets (seeded, uniform) in the paper's bounds (kp 0..10, ki 0..100,
kd 0..10, wd 1..50) and in opened bounds (kp 0..500, ki 0..2000, kd 0..50, wd 0.1..1000),
with 0, 1 and 2 ticks of command delay (``PlantParams.command_delay``; 1 tick is what the
real-time HIL loop adds), on the paper's plant and on the shipped rigs of ``config/rigs``
(their own delay replaced by the one of the column).

Usage: ``python bench/bench_safety.py [--json] [--samples N] [--seed S]``.  ``--json`` prints
one object: ``peak_ratio`` maps the delay in ticks to the largest ratio over both bounds sets
and every plant, ``by_bounds`` maps each bounds set to the same, ``by_plant`` maps each plant
to it, and ``worst`` gives, per bounds set and delay, the gain set with the largest ratio and
the plant it was on.  Benchmarks print figures; they never assert.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), os.pardir))

from dcmotor_ros.commands.simulate import load_config  # noqa: E402
from dcmotor_ros.core.config import ControllerParams, PlantParams, replace  # noqa: E402
from dcmotor_ros.core.problem import PAPER_BOUNDS  # noqa: E402
from dcmotor_ros.core.simulate import Scenario, simulate  # noqa: E402

RIGS = os.path.join(os.path.dirname(os.path.abspath(__file__)), os.pardir, 'config', 'rigs')
BOUNDS = {
    'paper': PAPER_BOUNDS,
    'opened': {'kp': (0.0, 500.0), 'ki': (0.0, 2000.0), 'kd': (0.0, 50.0), 'wd': (0.1, 1000.0)},
}
DELAYS = (0, 1, 2)


def random_gains(bounds: dict, n: int, rng: np.random.Generator) -> np.ndarray:
    """Return n gain vectors uniform in ``bounds``; shape (n, 4)."""
    lo = np.array([bounds[g][0] for g in ('kp', 'ki', 'kd', 'wd')])
    hi = np.array([bounds[g][1] for g in ('kp', 'ki', 'kd', 'wd')])
    return lo + (hi - lo) * rng.random((n, 4))


def plants() -> dict[str, tuple[PlantParams, ControllerParams]]:
    """Return the paper's plant and every shipped rig, read with the project's config reader."""
    out = {'model': (PlantParams(), ControllerParams())}
    for path in sorted(glob.glob(os.path.join(RIGS, '*.yaml'))):
        out[os.path.splitext(os.path.basename(path))[0]] = load_config([path])
    return out


def peak_ratios(plant: PlantParams, ctrl: ControllerParams, gains: np.ndarray) -> np.ndarray:
    """Return peak |i_a| / current_limit of each gain set on the paper's step; shape (n,)."""
    resp = simulate(plant, ctrl, gains, Scenario())
    return resp.current_peak / ctrl.current_limit


def main(argv=None) -> int:
    """Run the benchmark and print a table, or one JSON object with ``--json``."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    ap.add_argument('--json', action='store_true', help='print one JSON object')
    ap.add_argument('--samples', type=int, default=500, help='gain sets per bounds set')
    ap.add_argument('--seed', type=int, default=2026)
    args = ap.parse_args(argv)

    rng = np.random.default_rng(args.seed)
    sets = {name: random_gains(b, args.samples, rng) for name, b in BOUNDS.items()}
    rows = []
    for plant_name, (plant, ctrl) in plants().items():
        for bounds_name, gains in sets.items():
            for d in DELAYS:
                r = peak_ratios(replace(plant, command_delay=d), ctrl, gains)
                i = int(np.argmax(r))
                rows.append({'plant': plant_name, 'bounds': bounds_name, 'delay': d,
                             'max': float(r[i]), 'p99': float(np.quantile(r, 0.99)),
                             'over_1_05': int(np.sum(r > 1.05)), 'gains': gains[i].tolist()})

    def largest(**match) -> dict:
        return {str(d): max(x['max'] for x in rows if x['delay'] == d and
                            all(x[k] == v for k, v in match.items())) for d in DELAYS}

    if args.json:
        worst = {b: {str(d): max((x for x in rows if x['bounds'] == b and x['delay'] == d),
                                 key=lambda x: x['max']) for d in DELAYS} for b in BOUNDS}
        print(json.dumps({
            'samples': args.samples, 'seed': args.seed,
            'peak_ratio': largest(),
            'by_bounds': {b: largest(bounds=b) for b in BOUNDS},
            'by_plant': {p: largest(plant=p) for p in dict.fromkeys(x['plant'] for x in rows)},
            'worst': {b: {d: {'ratio': w['max'], 'plant': w['plant'], 'gains': w['gains']}
                          for d, w in ws.items()} for b, ws in worst.items()},
        }, indent=2))
        return 0
    print(f'peak |i_a| / current_limit, paper step, {args.samples} gain sets per bounds set '
          f'(seed {args.seed})')
    print(f'{"plant":8s} {"bounds":7s} {"delay":>5s} {"max":>7s} {"p99":>7s} {">1.05":>6s}  '
          'worst gains (kp, ki, kd, wd)')
    for x in rows:
        g = ', '.join(f'{v:.4g}' for v in x['gains'])
        print(f'{x["plant"]:8s} {x["bounds"]:7s} {x["delay"]:5d} {x["max"]:7.3f} '
              f'{x["p99"]:7.3f} {x["over_1_05"]:6d}  {g}')
    print('largest ratio by delay:', ', '.join(f'{d} ticks {v:.3f}'
                                               for d, v in largest().items()))
    return 0


if __name__ == '__main__':
    sys.exit(main())
