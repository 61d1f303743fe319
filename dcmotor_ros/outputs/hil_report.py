# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The ``report.md`` and PNGs of a ``ga_tuner`` run, from its results document.

Every number comes from the run: the results document (``results.json``), the recorded
response of the best gains, the model's response of the same gains, and the bag's topic counts.
"""

from __future__ import annotations

import math
import os
from typing import Any, Mapping, Sequence

import numpy as np

from dcmotor_ros.core.controller import GAIN_NAMES
from dcmotor_ros.core.identify import interval_digits
from dcmotor_ros.core.margins import Margins
from dcmotor_ros.core.simulate import Response

from . import plots

__all__ = ['render', 'write_outputs', 'calibration_section', 'margins_section']

_METRICS = (('overshoot', '%'), ('rise_time', 's'), ('settling_time', 's'),
            ('steady_state_error', 'rad/s'), ('iae', 'rad'), ('itae', 'rad s'),
            ('effort', 'V^2 s'))


def _f(x: Any, digits: int = 5) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return 'n/a'
    if isinstance(x, (int, np.integer)) and not isinstance(x, bool):
        return str(int(x))
    return f'{float(x):.{digits}g}'


def _gains(g: Mapping[str, float]) -> str:
    return ' | '.join(_f(g[n]) for n in GAIN_NAMES)


def render(doc: Mapping[str, Any], figures: Mapping[str, str],
           topics: Mapping[str, tuple[str, int]]) -> str:
    """
    Write the report as Markdown.

    Parameters
    ----------
    doc : mapping
        The results document of the run (what ``results.json`` holds).
    figures : mapping
        ``name -> file name`` of the PNGs (relative to the report).
    topics : mapping
        ``topic -> (type, count)`` of the readable pieces of the run's (last) bag; the pieces
        that cannot be read are listed from the document's ``bag_skipped``.

    Returns
    -------
    str
        The text of ``report.md``.

    """
    s = doc['settings']
    mode = doc['mode']
    live = {'model': 'the in-process batch model',
            'hil': 'the live ROS loop (every individual recorded and scored)',
            'hybrid': 'the model, then its top {} re-scored on the live ROS loop'.format(
                s['hybrid_top_k']),
            'calibrated': 'the model identified from live experiments, its top {} verified on '
                          'the live ROS loop'.format(s['hybrid_top_k'])}[mode]
    c = doc['evaluation_counts']
    rigs = ', '.join(f'`{r}`' for r in doc['rigs']) or 'none'
    L = ['# ga_tuner report', '']
    if doc.get('status') == 'failed':
        L += [f'**The run failed**: {doc.get("failure")}. No tuned parameter file was written; '
              'the gains below are the best the GA saw, not gains to use.', '']
    budget = (f'population {s["population_size"]}, at most {s["max_generations"]} '
              'generations' if mode == 'hil' else
              f'population {s.get("model_population_size", s["population_size"])}, at '
              f'most {s.get("model_generations", s["max_generations"])} generations')
    L += [f'Mode **{mode}**: GA on {live}. Objective `{doc["objective"]}` on the '
          f'tacho-measured velocity, step to {s["setpoint"]:.5g} rad/s over {s["horizon"]:g} s. '
          f'Profile `{s["profile"]}`, seed {s["seed"]}, {budget}. Rigs: {rigs}.', '',
          '## Best gains', '',
          '| | kp | ki | kd | wd | cost |', '|---|---|---|---|---|---|',
          f'| picked ({"live loop" if doc["cost_source"] == "hil" else "model"} score) | '
          f'{_gains(doc["gains"])} | {_f(doc["cost"], 6)} |']
    gb = doc['ga_best']
    L.append(f'| best of the GA (scored on the {gb["scored_on"]}) | {_gains(gb["gains"])} | '
             f'{_f(gb["cost"], 6)} |')
    n = doc['polish_steps']
    L += ['', f'The GA ran {doc["generations"]} generations'
          + (f' + {n} polish step{"s" if n != 1 else ""}' if n else '')
          + f', {doc["evaluations"]} evaluations, and stopped: {doc["stop_message"]} '
          f'(`{doc["stop_reason"]}`). Wall time {doc["job_wall_time_s"]:.1f} s.', '']
    for flag in doc.get('bound_flags', []):
        L.append(f'- note: {flag}')
    if doc.get('bound_flags'):
        L.append('')
    if doc.get('applied') is not None:
        L += [('The best gains were applied to every rig\'s controller.' if doc['applied']
               else 'Applying the best gains failed: ' + '; '.join(doc['apply_problems'])), '']

    L += ['## Step response of the picked gains', '',
          '| metric | live loop | model | unit |', '|---|---|---|---|']
    hm, mm = doc.get('hil_metrics') or {}, doc['model_metrics']
    L.append(f'| cost ({doc["objective"]}) | {_f(doc.get("hil_cost"), 6)} | '
             f'{_f(doc["model_cost"], 6)} | |')
    for name, unit in _METRICS:
        L.append(f'| {name} | {_f(hm.get(name))} | {_f(mm.get(name))} | {unit} |')
    if doc.get('hil_cost') is not None and doc['model_cost']:
        gap = doc['hil_cost'] - doc['model_cost']
        pct = _f(100 * gap / doc['model_cost'], 3)
        L += ['', f'Model-vs-live cost gap: {_f(gap, 4)} ({pct} % of the model cost).']
    L += ['', f'![response]({figures["response"]})', '']
    L += margins_section(doc, figures)

    if doc['hybrid']:
        L += ['## Hybrid: the model\'s top individuals on the live loop', '',
              '| # | kp | ki | kd | wd | model cost | live cost | gap | gap % | status |',
              '|---|---|---|---|---|---|---|---|---|---|']
        for i, r in enumerate(doc['hybrid']):
            rel = r['relative_gap']
            L.append(f'| {i} | {_gains(r["gains"])} | {_f(r["model_cost"], 6)} | '
                     f'{_f(r["hil_cost"], 6)} | {_f(r["gap"], 3)} | '
                     f'{_f(None if rel is None else 100 * rel, 3)} | {r["status"]} |')
        L += ['', 'The live loop runs the same compiled plant and controller as the model; a '
              'gap comes from what the loop adds (in real time: a tick of command delay and '
              'timing jitter; in lockstep the loop reproduces the model).', '']
    if doc.get('calibration_rounds'):
        L += calibration_section(doc)
    if 'overlay' in figures:
        L += [f'![model vs live loop]({figures["overlay"]})', '']

    L += ['## Convergence', '', f'![convergence]({figures["convergence"]})', '',
          '| generation | phase | evaluations | best | mean | time s |',
          '|---|---|---|---|---|---|']
    for h in doc['history']:
        L.append(f'| {h["generation"]} | {h["phase"]} | {h["evaluations"]} | '
                 f'{_f(h["best"], 6)} | {_f(h["mean"], 6)} | {_f(h["time"], 4)} |')
    L.append('')

    if mode != 'model':
        L += ['## Live evaluations', '',
              f'{c["valid"]} valid, {c["rejected"]} rejected by the controller (penalized), '
              f'{c["failed"]} failed after retries (penalized), {c.get("aborted", 0)} '
              'aborted by the safety supervisor (penalized), '
              f'{c.get("tripped", 0)} tripped the rig (penalized, fault cleared), '
              f'{c.get("outside_trips", 0)} trips of a rig outside any run\'s step (blamed '
              'on no run, cleared), '
              f'{c["retries"]} retries '
              '(recordings with gaps or lost samples, or a rig that went away).', '']
    L += ['## Files', '',
          '- `results.json`: everything above, with the per-generation history',
          '- `pid_controller.yaml`: the picked gains with the rest of the controller, for '
          '`--ros-args --params-file` (section `/**/pid_controller`: any namespace)',
          '- `pid_controller.load.yaml`: the same without the read-only `rate_hz`, for '
          '`ros2 param load` onto a running controller',
          '- `checkpoint.json`: the GA state after the last generation (`resume`)']
    for bag in doc['bags']:
        L.append(f'- `{os.path.basename(bag)}/`: rosbag2 ({s["storage"]}, version 9)')
    L += ['', '| topic | type | messages |', '|---|---|---|']
    for name in sorted(topics):
        L.append(f'| `{name}` | {topics[name][0]} | {topics[name][1]} |')
    if doc.get('bag_skipped'):
        L += ['', 'Pieces of the bag that cannot be read (skipped, not counted above):', '']
        L += [f'- {line}' for line in doc['bag_skipped']]
    L.append('')
    return '\n'.join(L)


#: The margins of a results document: key, heading, unit, digits.
_MARGINS = (('gain_margin', 'gain margin', '', 4), ('gain_margin_db', 'gain margin', 'dB', 4),
            ('phase_margin_deg', 'phase margin', 'deg', 4),
            ('crossover_rad_s', 'gain crossover', 'rad/s', 4),
            ('phase_crossover_rad_s', 'phase crossover', 'rad/s', 4),
            ('delay_margin_s', 'delay margin', 's', 4))


def margins_section(doc: Mapping[str, Any], figures: Mapping[str, str]) -> list[str]:
    """Return the report's lines on the stability margins (none without ``margins``)."""
    m = doc.get('margins')
    if not m:
        return []
    rows = [('picked', m)]
    nominal = (doc.get('nominal_model') or {}).get('margins')
    if nominal:
        rows.append(("the nominal model's GA best", nominal))
    s = doc['settings']
    limit = s.get('min_phase_margin') or 0.0
    L = ['## Stability margins', '',
         f'Of the velocity loop on the {doc.get("margins_model", "model")} (linearized, '
         'discrete, with its command delay; docs/margins.md); n/a: no such crossover.' +
         (f' The GA on the model penalized a phase margin below {_f(limit)} deg.'
          if limit else ''), '',
         '| gains | ' + ' | '.join(f'{h}{f" [{u}]" if u else ""}' for _, h, u, _ in _MARGINS) +
         ' |', '|---' * (len(_MARGINS) + 1) + '|']
    for name, values in rows:
        L.append(f'| {name} | ' + ' | '.join(_f(values.get(k), d) for k, _, _, d in _MARGINS)
                 + ' |')
    if 'margins' in figures:
        L += ['', f'![margins]({figures["margins"]})']
    return L + ['']


def calibration_section(doc: Mapping[str, Any]) -> list[str]:
    """Return the report's lines on a calibrated run: parameters, fit, rounds, live runs."""
    live = doc['live_evaluations']
    unc = doc['identified_uncertainty']
    L = ['## Calibration: the rig identified from its responses', '',
         f'{live["total"]} live runs: {live["experiments"]} identification experiments with the '
         f'safe gains, {live["verifications"]} verifications, {live["retries"]} retries. The '
         'simulator\'s parameters were never read: the model starts from the nominal drive.',
         '', '| parameter | nominal | identified | 95 % interval | unit |',
         '|---|---|---|---|---|']
    skipped = doc.get('identification_skipped', {})
    for name, value in doc['identified'].items():
        u = unc.get(name, {})
        ci = u.get('ci95') or [None, None]
        interval = (f'none: {skipped[name]}' if name in skipped else
                    'none' if ci[0] is None or ci[1] is None else
                    ' .. '.join(interval_digits(ci[0], ci[1], value=value)))
        L.append(f'| `{name}` | {_f(doc["nominal_parameters"].get(name))} | {_f(value)} | '
                 f'{interval} | {u.get("unit", "")} |')
    for name, why in skipped.items():
        if name not in doc['identified']:
            L.append(f'| `{name}` | | not identified: {why} | | |')
    noise = doc.get('identified_noise_std') or {}
    if noise:
        L += ['', f'Sensor noise estimated from the residuals (in the GA\'s model): velocity '
              f'{_f(noise.get("velocity"), 3)} rad/s, current {_f(noise.get("current"), 3)} A.']
    L += ['', 'Fit % (100 (1 - ||y - yhat|| / ||y - mean(y)||)) of the identified model on the '
          'recordings of the last identification:', '',
          '| recording | velocity fit % | current fit % |', '|---|---|---|']
    for f in doc['fit_percent']:
        L.append(f'| {f["name"]} | {_f(f["velocity"], 4)} | {_f(f["current"], 4)} |')
    L += ['', '| round | recordings | GA cost (model) | best verified: model cost | live cost | '
          'gap % |', '|---|---|---|---|---|---|']
    for r in doc['calibration_rounds']:
        L.append(f'| {r["round"]} | {r["recordings"]} | {_f(r["ga_cost"], 6)} | '
                 f'{_f(r["model_cost"], 6)} | {_f(r["live_cost"], 6)} | '
                 f'{_f(None if r["gap"] is None else 100 * r["gap"], 3)} |')
    L += ['', '| round | origin | kp | ki | kd | wd | model cost | live cost | gap % | status |',
          '|---|---|---|---|---|---|---|---|---|---|']
    for r in doc['calibration_rounds']:
        for c in r['candidates']:
            rel = c['relative_gap']
            L.append(f'| {r["round"]} | {c["origin"]} | {_gains(c["gains"])} | '
                     f'{_f(c["model_cost"], 6)} | {_f(c["hil_cost"], 6)} | '
                     f'{_f(None if rel is None else 100 * rel, 3)} | {c["status"]} |')
    gap, spread = doc.get('gap'), doc.get('noise_spread') or 0.0
    L += ['', ('**Converged**' if doc.get('converged') else '**Not converged**') +
          f': the picked gains\' live cost is {_f(None if gap is None else 100 * gap, 3)} % '
          f'from their cost on the identified model (tolerance '
          f'{_f(100 * doc.get("calibration_tolerance", 0.0), 3)} %' +
          (f' + twice the {_f(100 * spread, 3)} % by which one noise realization\'s cost '
           f'spreads on the model, whose cost is the mean of {doc.get("noise_realizations")}'
           if spread else '') + ').']
    bounds = doc.get('bounds_used')
    if bounds:
        L += ['', 'Search bounds of the last GA on the identified model: ' + ', '.join(
            f'{k} {_f(lo)} .. {_f(hi)}' for k, (lo, hi) in bounds.items()) + '.']
        widened = doc.get('bounds_widened') or []
        L += ([f'Widened because the model\'s best sat on them: {"; ".join(widened)}.']
              if widened else ['No bound was widened.'])
    nm = doc['nominal_model']
    L += ['', 'What the untold (nominal) model would have given: its GA best '
          f'({_gains(nm["gains"])}) costs {_f(nm["nominal_model_cost"], 6)} on the nominal model, '
          f'{_f(nm["identified_model_cost"], 6)} on the identified model and '
          f'{_f(nm["live_cost"], 6)} live; the picked gains cost {_f(doc["cost"], 6)} live.', '']
    return L


def write_outputs(out: str, doc: dict, model_resp: Response, rec: Any,
                  hybrid: Sequence[dict], topics: Mapping[str, tuple[str, int]],
                  hybrid_model: Response | None = None,
                  margins: Margins | None = None) -> dict[str, str]:
    """
    Write the figures (response, convergence, model_vs_hil, margins PNGs) and ``report.md``.

    Parameters
    ----------
    out : str
        Output directory.
    doc : dict
        The results document.
    model_resp : Response
        The model's response of the picked gains.
    rec : Recording or None
        The live recording of the picked gains (a :class:`dcmotor_ros.hil.records.Recording`),
        None in model mode.
    hybrid : sequence of dict
        Hybrid rows (with their ``_recording``).
    topics : mapping
        ``topic -> (message type, message count)`` of the readable pieces of the run's (last)
        bag, for the topic table (:func:`dcmotor_ros.hil.bag.bag_topics`).
    hybrid_model : Response, optional
        The model's responses of the hybrid rows, in their order.
    margins : Margins, optional
        The picked gains' margins on the model, for the Bode plot ``margins.png``.

    Returns
    -------
    dict
        ``name -> path`` of the files written.

    """
    gains = doc['gains']
    title = (f'{doc["objective"]}: kp={gains["kp"]:.4g} ki={gains["ki"]:.4g} '
             f'kd={gains["kd"]:.4g} wd={gains["wd"]:.4g}')
    files = {}
    if rec is not None:
        r = rec.response()
        n = min(r.t.size, model_resp.t.size)
        # The model first, the live loop drawn over it (in lockstep they coincide).
        files['response'] = plots.plot_response(
            os.path.join(out, 'response.png'), r.t[:n],
            np.vstack([model_resp.velocity[0, :n], r.velocity[0, :n]]),
            np.vstack([model_resp.current[0, :n], r.current[0, :n]]),
            np.vstack([model_resp.voltage[0, :n], r.voltage[0, :n]]), r.reference[:, :n],
            labels=['model', f'live loop ({rec.rig})'], title=title)
    else:
        files['response'] = plots.plot_response(
            os.path.join(out, 'response.png'), model_resp.t, model_resp.velocity,
            model_resp.current, model_resp.voltage, model_resp.reference, labels=['model'],
            title=title, velocity_true=model_resp.velocity_true)
    files['convergence'] = plots.plot_convergence(
        os.path.join(out, 'convergence.png'), {doc['mode']: doc['history']},
        title=f'{doc["objective"]}, mode {doc["mode"]}, profile {doc["settings"]["profile"]}')
    recs = [(h, h['_recording']) for h in hybrid if h.get('_recording') is not None]
    if recs and hybrid_model is not None:
        files['overlay'] = plots.plot_live_vs_model(
            os.path.join(out, 'model_vs_hil.png'), recs, [hybrid.index(h) for h, _ in recs],
            hybrid_model, doc['settings']['setpoint'])
    if margins is not None:
        files['margins'] = plots.plot_margins(os.path.join(out, 'margins.png'), margins,
                                              title=f'{title} ({doc.get("margins_model")})')
    rel = {k: os.path.basename(v) for k, v in files.items()}
    text = render(doc, rel, topics)
    files['report.md'] = os.path.join(out, 'report.md')
    with open(files['report.md'], 'w', encoding='utf-8') as fh:
        fh.write(text)
    return files
