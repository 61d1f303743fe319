# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The ``report.md`` of ``dcmotor reproduce``: every number in it comes from the run's data.

:func:`check_conclusions` turns the paper's section 6 into measured yes/no facts;
:func:`render` writes the Markdown from the dictionary that ``dcmotor reproduce --json`` also
writes.  The only numbers not computed here are the paper's own (Table 4), in
:data:`PAPER_TABLE4`.
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

from dcmotor_ros.core.config import PAPER_GAINS

__all__ = ['PAPER_TABLE4', 'MODEL_TITLES', 'check_conclusions', 'render']

#: The seed paper's Table 4: (kp, ki, kd, wd) or None where not given, and generations.
PAPER_TABLE4: dict[str, dict[str, Any]] = {
    'itse': {'gains': None, 'generations': 62},
    'itae': {'gains': PAPER_GAINS['itae'], 'generations': 67},
    'peak_overshoot': {'gains': PAPER_GAINS['peak_overshoot'], 'generations': 51},
    'abs_error': {'gains': PAPER_GAINS['abs_error'], 'generations': 24},
    'squared_error': {'gains': None, 'generations': None},
}
MODEL_TITLES = {'itse': 'ITSE', 'itae': 'ITAE', 'peak_overshoot': 'Peak overshoot',
                'abs_error': 'Abs error', 'squared_error': 'Squared error'}
_PROFILES = ('matlab', 'default')


def _f(x: Any, digits: int = 4) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return 'n/a'
    if isinstance(x, int):
        return str(x)
    return f'{x:.{digits}g}'


def _rise(m: Mapping[str, Any]) -> float:
    v = m.get('rise_time')
    return math.inf if v is None or not math.isfinite(v) else v


def check_conclusions(metrics: Mapping[str, Mapping[str, Any]],
                      setpoint: float) -> list[dict[str, Any]]:
    """
    Check the paper's conclusions on one set of tuned controllers.

    Comparisons allow for ties: 1 ms on times, 0.1 % of the setpoint on velocities, 0.01
    percentage points on overshoot.

    Parameters
    ----------
    metrics : mapping
        ``model -> step metrics`` (``rise_time``, ``overshoot``, ``steady_state_error``,
        ``abs_error``; None or NaN when not reached) for some of the paper's five models.
    setpoint : float
        The setpoint, rad/s (scales the velocity tolerance).

    Returns
    -------
    list of dict
        ``claim``, ``holds`` (True, False, or None when the models needed are missing) and
        ``detail`` (the measured numbers, in words).

    """
    have = [m for m in MODEL_TITLES if m in metrics]
    out = []
    t_tol, v_tol, os_tol = 1e-3, 1e-3 * abs(setpoint), 1e-2

    def add(claim, needed, test):
        if not all(n in metrics for n in needed) or len(have) < 2:
            out.append({'claim': claim, 'holds': None,
                        'detail': 'not measurable: models missing'})
            return
        holds, detail = test()
        out.append({'claim': claim, 'holds': bool(holds), 'detail': detail})

    def extreme(key, fn, best):
        vals = {m: fn(metrics[m]) for m in have}
        winner = best(vals, key=vals.get)
        return vals, winner

    def fastest():
        vals, win = extreme('rise', _rise, min)
        text = ', '.join(f'{MODEL_TITLES[m]} ' + (f'{_f(v)} s' if math.isfinite(v) else
                                                  'not reached') for m, v in vals.items())
        return vals['itae'] <= vals[win] + t_tol, f'10-90 % rise times: {text}'

    def least_sse():
        vals, win = extreme('sse', lambda m: abs(m['steady_state_error'] or 0.0), min)
        text = ', '.join(f'{MODEL_TITLES[m]} {_f(v, 3)}' for m, v in vals.items())
        return vals['itae'] <= vals[win] + v_tol, f'abs. steady-state error [rad/s]: {text}'

    def most_overshoot():
        vals, win = extreme('os', lambda m: m['overshoot'] or 0.0, max)
        others = max(v for m, v in vals.items() if m != 'itae')
        text = ', '.join(f'{MODEL_TITLES[m]} {_f(v, 3)} %' for m, v in vals.items())
        return vals['itae'] > others + os_tol, f'overshoot: {text}'

    def least_deviation():
        vals, win = extreme('dev', lambda m: m['abs_error'], min)
        text = ', '.join(f'{MODEL_TITLES[m]} {_f(v, 3)}' for m, v in vals.items())
        return vals['abs_error'] <= vals[win] + v_tol, \
            f'peak deviation from the command [rad/s]: {text}'

    def slower_rise():
        a, b = _rise(metrics['abs_error']), _rise(metrics['itae'])
        return a > b + t_tol, f'rise time: Abs error {_f(a)} s, ITAE {_f(b)} s'

    add('ITAE gives the fastest response (shortest rise time)', ['itae'], fastest)
    add('ITAE gives the smallest steady-state error', ['itae'], least_sse)
    add('ITAE has more overshoot than the other models', ['itae'], most_overshoot)
    add('Absolute error gives the least deviation of the output from the command '
        '(smallest peak deviation)', ['abs_error'], least_deviation)
    add('Absolute error takes longer to reach the command than ITAE (longer rise time)',
        ['abs_error', 'itae'], slower_rise)
    return out


def _metrics_row(label: str, m: Mapping[str, Any] | None) -> str:
    if m is None:
        return f'| {label} | n/a | n/a | n/a | n/a | n/a |'
    return (f'| {label} | {_f(m["overshoot"], 3)} | {_f(m["rise_time"])} | '
            f'{_f(m["settling_time"])} | {_f(m["steady_state_error"], 3)} | {_f(m["itae"])} |')


def _gains(g: Sequence[float] | None) -> str:
    return ' | '.join(_f(v) for v in g) if g is not None else 'n/a | n/a | n/a | n/a'


def render(data: Mapping[str, Any]) -> str:
    """
    Write the report as Markdown from the data of a ``dcmotor reproduce`` run.

    Returns
    -------
    str
        The text of ``report.md``.

    """
    s = data['settings']
    runs, paper = data['runs'], data['paper']
    models = list(runs)
    variant = ('as literally coded in the paper (`*_paper`)' if s['literal']
               else 'as intended (see `dcmotor_ros/core/metrics.py`)')
    L = ['# Reproduction of the seed paper: Table 4 and Figs. 5-9', '',
         f'Generated by `dcmotor reproduce` in {data["runtime_s"]:.1f} s. GA: seed '
         f'{s["seed"]} + the model\'s index (0 for ITSE ... 4 for squared error; '
         '`dcmotor tune --fitness MODEL --profile PROFILE --seed N` repeats one row), '
         f'population {s["population"]}, at most {s["generations"]} generations; '
         f'step to {s["setpoint"]:.5g} rad/s (the paper\'s 1 V command), {s["horizon"]:g} s '
         f'horizon at {1.0 / data["dt"]:g} Hz. The error models are scored {variant} on the '
         'tacho-measured velocity (what a real rig observes). `matlab` is MATLAB `ga` as the '
         'paper ran it; `default` is our profile (see the README).', '']

    L += ['## Table 4 side by side', '',
          '| model | source | Kp | Ki | Kd | wd | generations | cost | stop |',
          '|---|---|---|---|---|---|---|---|---|']
    for m in models:
        p = PAPER_TABLE4[m]
        L.append(f'| {MODEL_TITLES[m]} | paper | {_gains(p["gains"])} | '
                 f'{_f(p["generations"])} | | |')
        for prof in _PROFILES:
            r = runs[m][prof]
            gens = str(r['generations']) + (f' + {r["polish_steps"]} polish'
                                            if r['polish_steps'] else '')
            L.append(f'| | ours, {prof} | {_gains(r["gains"])} | {gens} | {_f(r["cost"])} | '
                     f'{r["stop_reason"]} |')
    L += ['', 'Costs are in the units of each model (ITAE rad s, ITSE rad^2, squared error '
          'rad^2/s, peak overshoot %, abs error rad/s).', '']

    L += ['## Step metrics of every controller', '',
          'Overshoot %, 10-90 % rise time s, 2 % settling time s, steady-state error rad/s '
          '(setpoint minus the mean of the last 5 %), ITAE rad s; n/a: not reached within the '
          'horizon.', '',
          '| model, controller | overshoot | rise | settling | ss error | ITAE |',
          '|---|---|---|---|---|---|']
    for m in models:
        p = paper.get(m)
        if p and p.get('metrics'):
            L.append(_metrics_row(f'{MODEL_TITLES[m]}, paper gains', p['metrics']))
        for prof in _PROFILES:
            L.append(_metrics_row(f'{MODEL_TITLES[m]}, ours {prof}', runs[m][prof]['metrics']))
    L.append('')

    L += ['## The paper\'s gains on our model', '',
          'The paper does not give its current controller (nor the PWM/comparator details), so '
          'its gains cannot behave here exactly as in its Figs. 5-9; our current loop is a PI '
          'derived by pole-zero cancellation for 200 rad/s (docs/controller.md). Re-simulated '
          'on our model:', '',
          '| model | Kp | Ki | Kd | wd | overshoot % | rise s | settling s | ITAE | '
          'phase margin deg |', '|---|---|---|---|---|---|---|---|---|---|']
    for m, p in paper.items():
        if p.get('metrics'):
            mm = p['metrics']
            L.append(f'| {MODEL_TITLES[m]} | {_gains(p["gains"])} | '
                     f'{_f(mm["overshoot"], 3)} | {_f(mm["rise_time"])} | '
                     f'{_f(mm["settling_time"])} | {_f(mm["itae"])} | '
                     f'{_f(p["margins"]["phase_margin"], 3)} |')
    L.append('')

    L += ['## Classical baselines on the same plant', '',
          'Designed on the linear frequency response of the velocity loop (closed current '
          'loop, motor, tacho, ZOH half sample; `dcmotor_ros/core/baseline.py`), then '
          'simulated with every saturation like the GA\'s candidates.', '',
          '| design | Kp | Ki | Kd | wd | PM deg | GM dB | crossover rad/s | overshoot % | '
          'rise s | settling s | ITAE |', '|---|---|---|---|---|---|---|---|---|---|---|---|']
    for b in data['baselines']:
        mm = b['metrics']
        L.append(f'| {b["name"]} | {_gains(b["gains"])} | {_f(b["phase_margin"], 3)} | '
                 f'{_f(b["gain_margin"], 3)} | {_f(b["crossover"], 3)} | '
                 f'{_f(mm["overshoot"], 3)} | {_f(mm["rise_time"])} | '
                 f'{_f(mm["settling_time"])} | {_f(mm["itae"])} |')
    if 'itae' in runs:
        best = min((runs['itae'][p]['metrics']['itae'], p) for p in _PROFILES)
        cls = min(data['baselines'], key=lambda b: b['metrics']['itae'])
        inside = [b for b in data['baselines'] if b.get('in_bounds')]
        L += ['', f'Best ITAE of the GA inside the paper\'s bounds: {_f(best[0])} rad s '
              f'({best[1]} profile). Best classical design: {cls["name"]}, '
              f'{_f(cls["metrics"]["itae"])} rad s'
              + (' (outside the paper\'s bounds).' if not cls.get('in_bounds') else '.')]
        for b in inside:
            L.append(f'Classical design inside the bounds: {b["name"]}, '
                     f'{_f(b["metrics"]["itae"])} rad s.')
    L += [''] + [f'- {b["name"]}: {b["note"]}' for b in data['baselines']] + ['']

    L += ['## The paper\'s conclusions, measured', '',
          'Section 6 of the paper, checked on each set of five controllers ("holds" means the '
          'measured numbers agree with the sentence).', '']
    for label, checks in data['conclusions'].items():
        L += [f'### {label}', '', '| claim | holds | measured |', '|---|---|---|']
        for c in checks:
            verdict = {True: 'yes', False: 'no', None: 'n/a'}[c['holds']]
            L.append(f'| {c["claim"]} | {verdict} | {c["detail"]} |')
        L.append('')

    L += ['## Figures', '']
    for m in models:
        L.append(f'- {MODEL_TITLES[m]} (the paper\'s Fig. {5 + list(MODEL_TITLES).index(m)}): '
                 f'![{m}]({data["figures"][m]})')
    for key in ('overlay', 'baselines', 'convergence'):
        if key in data['figures']:
            L.append(f'- {key}: ![{key}]({data["figures"][key]})')
    L.append('')

    reasons = sorted({r['matlab']['stop_reason'] for r in runs.values()})
    L += ['## Notes', '',
          f'- Generations: our `matlab` runs stopped after {_range(runs, "matlab")} '
          f'generations ({", ".join(reasons)}). A {s["stall_generations"]}-generation stall '
          'window cannot stop before generation '
          f'{s["stall_generations"]}, so the paper\'s 24 generations (abs error) did not come '
          'from it; older MATLAB releases also had a 20 s stall *time* limit by default, '
          'which, with one Simulink run per individual, would stop that early.',
          '- The paper\'s Table 4 has no gains for ITSE and squared error; its figures are '
          'not reproduced numerically here, only their equivalents from our runs.',
          '- Every number in this report except the paper\'s Table 4 was computed by this run; '
          '`--json` writes the same data.', '']
    return '\n'.join(L)


def _range(runs: Mapping[str, Any], profile: str) -> str:
    gens = sorted(r[profile]['generations'] for r in runs.values())
    return f'{gens[0]}' if gens[0] == gens[-1] else f'{gens[0]} to {gens[-1]}'
