# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The tuning job of the ``ga_tuner`` node: the GA in model, HIL, hybrid or calibrated mode.

One ask/tell loop for every mode; only the scorer of a population differs: the batch model
(:class:`~dcmotor_ros.core.problem.TuningProblem`), the live rigs
(:class:`~dcmotor_ros.hil.pool.RigPool`), the model with the final top k re-scored live
(``hybrid``), or identification and live verification rounds
(:mod:`~dcmotor_ros.hil.calibration`).  After every generation the bag's file is closed, the
GA state checkpointed (``<output_dir>/checkpoint.json``) and a progress entry handed to the
caller.  The ``stop`` event aborts the generation in flight (``resume`` continues from the
checkpoint to the result of an uninterrupted run); the ``cancel`` event ends the run after the
evaluations in flight and writes the outputs for what was done.  Nothing here imports rclpy:
the live scorer is passed in.  Modes and outputs: docs/ga_tuner.md.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import threading
import time
from typing import Any, Callable, ContextManager, NamedTuple, Protocol, Sequence

import numpy as np

from dcmotor_ros.core import config as cfg
from dcmotor_ros.core import ga
from dcmotor_ros.core.controller import GAIN_NAMES
from dcmotor_ros.core.errors import CheckpointError
from dcmotor_ros.core.metrics import metrics_of
from dcmotor_ros.core.objective import PENALTY, Objective
from dcmotor_ros.core.problem import TuningProblem, bound_flags
from dcmotor_ros.core.simulate import Scenario
from dcmotor_ros.outputs.files import (LOAD_SAFE, gains_margins, tune_record, write_json,
                                       write_params_file)

from . import settings as st
from .bag import BagWriter, bag_topics, controller_custom_data
from .errors import BagError, Cancelled, Interrupted, NoValidEvaluation
from .safety import LIMIT_SHARE, run_current_limit, run_limit_parameters
from .records import STATUSES, Evaluation, Recording

__all__ = ['Interrupted', 'LiveScorer', 'TuningJob', 'resumed_settings']

#: Settings a resumed run takes from its checkpoint (they define the problem and the GA).
PROBLEM_KEYS = ('fitness', 'measurement_noise_std', 'profile', 'population_size',
                'max_generations', 'model_population_size', 'model_generations',
                'stall_generations', 'seed', 'min_phase_margin', 'bounds', 'setpoint', 'horizon',
                'mode', 'hybrid_top_k')


class LiveScorer(Protocol):
    """What the job needs of the live loop (implemented by :class:`~.pool.RigPool`)."""

    rigs: Sequence[str]

    def evaluate(self, X: np.ndarray, generation: int,
                 bag: BagWriter | None) -> list[tuple[Evaluation, Recording | None]]:
        """Score every row of ``X`` on the rigs; one (evaluation, recording) per row."""

    def apply(self, gains: Sequence[float]) -> list[str]:
        """Set gains on every rig's controller; return the problems (empty when all took)."""

    def take_outside_trips(self) -> dict[str, int]:
        """Return rig -> its trips outside any run's step since the last call."""

    def restore(self) -> list[str]:
        """Give every rig's controller its safe gains, own limit and envelope back; problems."""

    def use_objective(self, objective: Objective) -> None:
        """Score every evaluation from now on with ``objective``."""

    def paused(self) -> ContextManager[None]:
        """Hold the lockstep rigs' simulated time within the context (work on the model)."""


def resume_advice(mode: str, checkpoint: str, started: float, resumed_from: str,
                  spell: Callable[[str], str]) -> str:
    """
    Say what an interrupted run leaves to resume, in one sentence.

    ``checkpoint`` is the run's checkpoint file, ``started`` the run's start (``time.time()``:
    an older checkpoint is an earlier run's), ``resumed_from`` the checkpoint it continued
    ('' if none); ``spell(path)`` writes the option that resumes from ``path``.
    """
    if mode == 'calibrated':
        return ('a calibrated run cannot be resumed (its identification recordings are in no '
                'checkpoint): nothing to continue, start it again')
    if os.path.isfile(checkpoint) and os.path.getmtime(checkpoint) >= started:
        return (f'{checkpoint} holds the last complete generation: continue with '
                f'{spell(checkpoint)}')
    if resumed_from:
        return (f'no generation completed since {resumed_from}: continue from it again with '
                f'{spell(resumed_from)}')
    return 'no generation was completed, so there is no checkpoint: nothing to resume'


def resumed_settings(s: st.TunerSettings) -> tuple:
    """
    Return the settings of a resumed run: the problem settings come from its checkpoint.

    Returns
    -------
    settings, changes, ga, meta
        The settings to run with, the problem settings that differ from ``s``, the GA in the
        checkpoint's state and the checkpoint's meta data.

    Raises
    ------
    CheckpointError
        When the file is not a ga_tuner checkpoint (or is corrupted).

    """
    run, meta = ga.GA.load(s.resume)
    if meta.get('command') != 'ga_tuner' or 'settings' not in meta:
        raise CheckpointError(f'{s.resume}: not a checkpoint of the ga_tuner')
    saved = meta['settings']
    changes = {}
    for key in PROBLEM_KEYS:
        if key not in saved:  # a checkpoint older than the setting: the setting as given
            continue
        value = saved[key]
        if key == 'bounds':
            value = tuple((n, *value[n]) for n in GAIN_NAMES)
        if getattr(s, key) != value:
            changes[key] = value
    return dataclasses.replace(s, **changes), changes, run, meta


class _Objective(NamedTuple):
    """A box and a cost function: the problem :func:`~dcmotor_ros.core.ga.minimize` takes."""

    lower: np.ndarray
    upper: np.ndarray
    evaluate: Callable[[np.ndarray], np.ndarray]


class TuningJob:
    """
    One tuning run: GA, scoring, checkpoints, bag, outputs.

    Parameters
    ----------
    settings : TunerSettings
        The run (``resume`` set: the problem settings come from the checkpoint).
    live : LiveScorer, optional
        The rigs; required for the ``hil`` and ``hybrid`` modes.
    plant, controller : PlantParams, ControllerParams, optional
        The model (``model`` and ``hybrid`` modes) and the controller written to
        ``pid_controller.yaml``; the node reads both from the live nodes when it can.
    log : callable, optional
        ``log(text)`` for one line per generation and notices.
    progress : callable, optional
        ``progress(entry)`` once per generation (see :meth:`progress_entry`).
    stop : threading.Event, optional
        Set to abort the run (raises :class:`Interrupted` from :meth:`run`).
    cancel : threading.Event, optional
        Set to end the run after the evaluations in flight, with the outputs of what was done
        (the live scorer must watch the same event, see :class:`~.pool.RigPool`).

    """

    def __init__(self, settings: st.TunerSettings, live: LiveScorer | None = None, *,
                 plant: cfg.PlantParams | None = None,
                 controller: cfg.ControllerParams | None = None,
                 log: Callable[[str], None] | None = None,
                 progress: Callable[[dict], None] | None = None,
                 stop: threading.Event | None = None,
                 cancel: threading.Event | None = None) -> None:
        self.log = log or (lambda text: None)
        self.cancel = cancel or threading.Event()
        self.progress = progress or (lambda entry: None)
        self.stop = stop or threading.Event()
        self.plant = plant or cfg.PlantParams()
        self.controller = controller or cfg.ControllerParams()
        self.resumed: ga.GA | None = None
        self.meta: dict[str, Any] = {}
        if settings.resume:
            settings = self._load_resume(settings)
        self.settings = settings
        st.check_run(settings)
        if settings.mode == 'calibrated' and self.resumed is not None:
            raise CheckpointError(f'{settings.resume}: a calibrated run cannot be resumed (its '
                                  'identification recordings are not in the checkpoint)')
        if settings.mode in ('hil', 'hybrid', 'calibrated') and live is None:
            raise ValueError(f'mode {settings.mode!r} needs live rigs')
        self.live = live
        self.objective = settings.objective()
        self.scenario = Scenario(setpoint=settings.setpoint, horizon=settings.horizon)
        limit = run_current_limit(settings.abort_current, self.controller.current_limit)
        if live is not None and limit < self.controller.current_limit:
            # The rigs' runners set it with every gain set (RigRunner.run_current_limit), and
            # the model the run scores, tunes or compares with has it too.
            self.log(f"the controller's current_limit {self.controller.current_limit:g} A is "
                     f'lowered to {limit:g} A for the run ({LIMIT_SHARE:g} x abort_current '
                     f'{settings.abort_current:g} A; its current_slew_rate with it): every '
                     'step, abort and rest stays within it, and the tuned parameter file holds '
                     'both')
            self.controller = cfg.replace(self.controller, **run_limit_parameters(
                settings.abort_current, self.controller.current_limit,
                self.controller.current_slew_rate))
        self.problem = TuningProblem(self.objective, self.plant, self.scenario, self.controller,
                                     settings.bounds_dict, settings.min_phase_margin)
        # The budget follows the cost of an evaluation: a live run in mode hil, a batch
        # simulation of the model in the other modes.  A live GA's few dozen runs sample the
        # box linearly; the geometric gene metric, which spreads the samples over four decades
        # of each gene, is for a model GA's thousands.
        live_ga = settings.mode == 'hil'
        self.config = ga.make_config(
            settings.profile,
            population=settings.population_size if live_ga else settings.model_population_size,
            max_generations=settings.max_generations if live_ga else settings.model_generations,
            stall_generations=settings.stall_generations,
            **({'scale_ratio': 1.0} if live_ga else {}))
        self.counts = {s: 0 for s in (*STATUSES, 'retries', 'model', 'outside_trips')}
        self.counts.update(self.meta.get('counts', {}))
        #: Rig -> its trips outside any run's step (between runs, before a step, after one).
        self.outside_trips: dict[str, int] = dict(self.meta.get('outside_trips', {}))
        self.bags: list[str] = list(self.meta.get('bags', []))
        self.best_live: tuple[float, Evaluation, Recording] | None = None
        self.bag: BagWriter | None = None
        self._virtual_ns = int(self.meta.get('virtual_ns', 0))
        self._t0 = time.monotonic()
    # -- set-up -------------------------------------------------------------------------------

    def _load_resume(self, s: st.TunerSettings) -> st.TunerSettings:
        s, changes, self.resumed, self.meta = resumed_settings(s)
        if changes:
            self.log('resume: using the checkpoint\'s ' + ', '.join(
                f'{k}={v!r}' for k, v in changes.items() if k != 'bounds') +
                (' and its bounds' if 'bounds' in changes else ''))
        self.plant = cfg.from_mapping(cfg.PlantParams, self.meta['plant'], s.resume)
        self.controller = cfg.from_mapping(cfg.ControllerParams, self.meta['controller'],
                                           s.resume)
        return s

    def _bag_path(self) -> str:
        base = self.settings.bag_path or os.path.join(self.settings.output_dir, 'bag')
        path, n = base, 1
        while os.path.exists(path):
            n += 1
            path = f'{base}_{n}'
        return path

    def _open_bag(self) -> BagWriter:
        path = self._bag_path()
        if os.path.dirname(path):
            os.makedirs(os.path.dirname(path), exist_ok=True)
        s = self.settings
        bag = BagWriter(path, s.storage, custom_data={
            'producer': 'dcmotor_ros ga_tuner', 'objective': str(self.objective),
            'mode': s.mode, 'profile': s.profile, 'seed': str(s.seed),
            'rigs': ','.join(self.live.rigs) if self.live else 'model',
            'resumed_from': s.resume, **controller_custom_data(self.controller)})
        self.bags.append(path)
        return bag

    def checkpoint_meta(self) -> dict:
        """Return what a checkpoint of this job stores beside the GA's state."""
        return {'command': 'ga_tuner', 'settings': self.settings.to_dict(),
                'plant': dataclasses.asdict(self.plant),
                'controller': dataclasses.asdict(self.controller),
                'counts': dict(self.counts), 'outside_trips': dict(self.outside_trips),
                'bags': list(self.bags),
                'virtual_ns': self._virtual_ns}

    # -- scoring ------------------------------------------------------------------------------

    def use_objective(self, objective: Objective) -> None:
        """Score with ``objective`` from now on, on the model and on the live rigs alike."""
        self.objective = objective
        if self.live is not None:
            self.live.use_objective(objective)

    def paused(self) -> ContextManager[None]:
        """Hold the lockstep rigs while the job works on the model only (they cost no CPU)."""
        return self.live.paused() if self.live is not None else contextlib.nullcontext()

    def check_stop(self) -> None:
        """Raise Interrupted when the job's stop event is set."""
        if self.stop.is_set():
            raise Interrupted('stopped')

    def _score_model(self, X: np.ndarray, generation: int) -> np.ndarray:
        resp = self.problem.simulate(X)
        self.problem.evaluations += X.shape[0]
        costs = self.problem.constrain(X, self.objective.score_response(
            resp, self.problem.n_variants))
        period = int(round(resp.dt * 1e9))
        for i in range(X.shape[0]):
            start = self._virtual_ns
            self._virtual_ns += period * resp.t.size
            ev = Evaluation(generation, i, tuple(float(v) for v in X[i]), float(costs[i]),
                            rig='model', source='model', metrics=metrics_of(resp, i),
                            start_ns=start, end_ns=self._virtual_ns - period,
                            samples=resp.t.size)
            self.counts['model'] += 1
            if self.bag is not None and self.settings.mode == 'model':
                # Hybrid: the bag holds the live loop only (model records would mix clocks).
                self.bag.write_evaluation(ev)
        return costs

    def score_live(self, X: np.ndarray, generation: int, scenario: Scenario | None = None,
                   pick: bool = True) -> tuple[np.ndarray, list]:
        """Score ``X`` live (with ``scenario`` instead of the run's); ``pick``: may be the best."""
        kw = {} if scenario is None else {'scenario': scenario}
        out = self.live.evaluate(X, generation, self.bag, **kw)
        self.check_stop()
        self._take_outside_trips()
        costs = np.array([ev.cost for ev, _ in out], dtype=float)
        for ev, rec in out:
            self.counts[ev.status] += 1
            self.counts['retries'] += ev.attempts - 1
            if ev.valid and rec is not None and ev.cost >= PENALTY:
                r = rec.response(ev.gains)
                why = self.objective.penalty_reasons(r.t, r.velocity, r.reference, r.voltage)
                self.log(f'evaluation {generation}/{ev.individual} on {ev.rig}: cost '
                         f'{ev.cost:g} (penalized: {why[0]})')
            if pick and ev.valid and rec is not None and (self.best_live is None or
                                                          ev.cost < self.best_live[0]):
                self.best_live = (ev.cost, ev, rec)
        return costs, out

    def _take_outside_trips(self) -> None:
        """Count the rigs' trips outside any run's step (blamed on no evaluation)."""
        for rig, n in self.live.take_outside_trips().items():
            self.outside_trips[rig] = self.outside_trips.get(rig, 0) + n
            self.counts['outside_trips'] += n

    # -- the loop -----------------------------------------------------------------------------

    def progress_entry(self, run: ga.GA, entry: dict) -> dict:
        """Return the progress record of a generation: ``entry`` with the run's best and ETA."""
        total = self.config.expected_evaluations
        done = run.evaluations
        rate = done / max(run.elapsed, 1e-9)
        eta = 0.0 if run.done else max(total - done, 0) / max(rate, 1e-9)
        return {**entry, 'best_gains': [float(v) for v in run.best_x],
                'eta_s': eta, 'expected_evaluations': total,
                'evals_per_s': rate, 'counts': dict(self.counts), 'stage': 'ga'}

    def run(self) -> dict:
        """
        Run (or continue) the tuning, write the outputs and return the results document.

        Raises
        ------
        Interrupted
            When ``stop`` was set; the bag is closed and the checkpoint of the last complete
            generation kept.
        Cancelled
            When ``cancel`` was set before the first generation was scored (nothing to output).

        """
        s = self.settings
        os.makedirs(s.output_dir, exist_ok=True)
        run = self.resumed or ga.GA(self.problem.lower, self.problem.upper, self.config,
                                    np.random.default_rng(s.seed))
        self.use_objective(self.objective)  # the rigs may have scored another job before
        self.bag = self._open_bag()
        try:
            if s.mode == 'calibrated':
                return self._calibrated()
            if s.mode == 'hil':
                self._evolve(run, 'live')
            else:
                with self.paused():
                    self._evolve(run, 'model')
            result = run.result()
            if not result.history:
                raise Cancelled('cancelled before the first generation was scored: no result')
            hybrid = []
            if s.mode == 'hybrid' and result.stop_reason != 'cancelled':
                try:
                    hybrid = self._hybrid(result)
                except Cancelled as exc:
                    self.log(f'{exc}; the result is the model\'s')
            self.check_stop()
            self.bag.close()
            doc = self._finish(result, hybrid)
        finally:
            self.bag.close()
        return doc

    def _evolve(self, run: ga.GA, scorer: str) -> None:
        """
        Run the GA to its end, each generation scored live or on the model (``scorer``).

        After each generation the bag's file is closed before the checkpoint counts it (after
        a kill, the bag holds every evaluation the checkpoint has, and resume redoes the rest),
        then the progress is logged and published.  A cancel ends the run after the
        generation in flight.
        """
        s = self.settings

        def evaluate(X: np.ndarray) -> np.ndarray:
            generation = len(run.history)
            if scorer == 'live':
                return self.score_live(X, generation)[0]
            return self._score_model(X, generation)

        def generation(run: ga.GA, entry: dict) -> None:
            self.bag.split()
            run.save(s.checkpoint, self.checkpoint_meta())
            info = self.progress_entry(run, entry)
            self.log(self._line(info))
            self.progress(info)
            self.check_stop()
            if self.cancel.is_set():
                run.stop('cancelled')

        self.check_stop()
        if self.cancel.is_set():
            run.stop('cancelled')
            return
        try:
            ga.minimize(_Objective(self.problem.lower, self.problem.upper, evaluate),
                        self.config, ga=run, callback=generation)
        except Cancelled as exc:
            self.log(str(exc))
            run.stop('cancelled')

    def _failure(self, source: str) -> str:
        """
        Say why a run that had live rigs has no gains to offer ('' when it has).

        The picked gains must have passed a live evaluation: a run whose every live
        evaluation was aborted, tripped, rejected or failed has none.
        """
        if self.settings.mode == 'model' or source == 'hil':
            return ''
        c = self.counts
        return (f'no valid live evaluation: {c["aborted"]} aborted, {c["tripped"]} tripped, '
                f'{c["rejected"]} rejected, {c["failed"]} failed of the live runs; '
                'check the abort limits (abort_current, abort_velocity), the safe gains and '
                'the bounds')

    def _line(self, e: dict) -> str:
        kp, ki, kd, wd = e['best_gains']
        c = e['counts']
        live = f' valid {c["valid"]} rejected {c["rejected"]} failed {c["failed"]} aborted ' \
            f'{c["aborted"]} tripped {c["tripped"]} retries {c["retries"]} trips outside runs ' \
            f'{c.get("outside_trips", 0)}' \
            if self.settings.mode == 'hil' else ''
        return (f'generation {e["generation"]} ({e["phase"]}): {e["evaluations"]}/'
                f'{e["expected_evaluations"]} evaluations, best {e["best"]:.6g} at kp={kp:.4g} '
                f'ki={ki:.4g} kd={kd:.4g} wd={wd:.4g}, {e["evals_per_s"]:.2f} evals/s, ETA '
                f'{e["eta_s"]:.0f} s{live}')

    def _hybrid(self, result: ga.GAResult) -> list[dict]:
        X = ga.top_k(result, self.settings.hybrid_top_k)
        model_costs = self.problem.evaluate(X)
        self.log(f'hybrid: re-scoring the top {X.shape[0]} of the model on the live loop')
        _, out = self.score_live(X, -1)
        rows = []
        for i, (ev, rec) in enumerate(out):
            mc, hc = float(model_costs[i]), float(ev.cost)
            rows.append({'gains': dict(zip(GAIN_NAMES, X[i].tolist())), 'model_cost': mc,
                         'hil_cost': hc if ev.valid else None, 'status': ev.status,
                         'reason': ev.reason, 'gap': hc - mc if ev.valid else None,
                         'relative_gap': (hc - mc) / mc if ev.valid and mc else None,
                         'rig': ev.rig, '_recording': rec})
            self.log(f'hybrid: #{i} model {mc:.6g} live {hc:.6g} ({ev.status})')
        self.progress({'stage': 'hybrid', 'generation': len(result.history),
                       'evaluations': result.evaluations + len(out), 'best': result.cost,
                       'best_gains': result.x.tolist(), 'eta_s': 0.0,
                       'counts': dict(self.counts)})
        return rows

    def _calibrated(self) -> dict:
        from .calibration import Calibration
        cal = Calibration(self)
        cal.run()
        self.problem = cal.problem  # the identified model: model costs and figures
        self.check_stop()
        self.bag.close()
        return self._finish(cal.result, cal.rows(), cal)

    # -- outputs ------------------------------------------------------------------------------

    def _finish(self, result: ga.GAResult, hybrid: list[dict], cal: Any = None) -> dict:
        s = self.settings
        valid = [r for r in hybrid if r['hil_cost'] is not None]
        if cal is not None:
            gains, cost, rec = cal.pick()
            source = 'hil' if cost is not None else 'model'
            cost = cost if cost is not None else result.cost
        elif s.mode == 'hybrid' and valid:
            pick = min(valid, key=lambda r: r['hil_cost'])
            gains = np.array([pick['gains'][n] for n in GAIN_NAMES])
            cost, source, rec = pick['hil_cost'], 'hil', pick['_recording']
        elif s.mode == 'hil' and self.best_live is not None:
            gains = np.asarray(self.best_live[1].gains, dtype=float)
            cost, source, rec = self.best_live[0], 'hil', self.best_live[2]
        else:
            gains, cost, source, rec = result.x, result.cost, 'model', None
        failure = self._failure(source)
        if self.live is not None:
            if not s.apply_best or failure:  # own gains back before the trips are counted
                for problem in self.live.restore():
                    self.log(f'warning: {problem}')
            self._take_outside_trips()  # those after the last run
        model_resp = self.problem.simulate(gains[None, :])
        model_cost = float(self.objective.score_response(model_resp)[0])
        picked = cal.picked() if cal is not None else None
        if picked is not None:  # on a noisy model the mean over its noise realizations
            model_cost = picked.model_cost
        model_metrics = metrics_of(model_resp)
        hil_metrics = metrics_of(rec.response(gains)) if rec is not None else None
        loop = gains_margins(self.problem.plants[0], self.controller, gains)
        record = tune_record(result, objective=str(self.objective),
                             settings=s.to_dict(),
                             metrics=hil_metrics if hil_metrics is not None else model_metrics,
                             bound_flags=bound_flags(gains, self.problem.bounds), margins=loop)
        wall = time.monotonic() - self._t0
        record.update({
            'gains': dict(zip(GAIN_NAMES, (float(v) for v in gains))), 'cost': float(cost),
            'cost_source': source, 'mode': s.mode, 'model_cost': model_cost,
            'margins_model': 'identified model' if cal is not None else 'model',
            'hil_cost': float(cost) if source == 'hil' else None,
            'model_metrics': model_metrics, 'hil_metrics': hil_metrics,
            'ga_best': {'gains': dict(zip(GAIN_NAMES, result.x.tolist())), 'cost': result.cost,
                        'scored_on': 'live loop' if s.mode == 'hil' else 'model'},
            'rigs': list(self.live.rigs) if self.live else [],
            'bags': list(self.bags), 'evaluation_counts': dict(self.counts),
            'outside_trips': dict(self.outside_trips),
            'hybrid': [{k: v for k, v in r.items() if not k.startswith('_')} for r in hybrid]
            if cal is None else [],
            'job_wall_time_s': wall, 'applied': None,
            'status': 'failed' if failure else 'done', 'failure': failure,
        })
        if cal is not None:
            record['ga_best']['scored_on'] = 'identified model'
            record.update(cal.document())
        if s.apply_best and self.live is not None and not failure:
            problems = self.live.apply(gains)
            record['applied'] = not problems
            record['apply_problems'] = problems
            self.log('applied the best gains to ' + ', '.join(self.live.rigs) if not problems
                     else 'apply_best: ' + '; '.join(problems))
        # The rigs have their gains: while the figures and files are written (seconds of
        # CPU), a lockstep loop at rest would take a core for nothing.
        with self.paused():
            self._write_outputs(record, gains, cost, source, result, model_resp, rec, hybrid,
                                loop, failure)
        kp, ki, kd, wd = gains
        self.log(f'best kp={kp:.6g} ki={ki:.6g} kd={kd:.6g} wd={wd:.6g} cost {cost:.6g} '
                 f'({source}); results in {s.output_dir}')
        return record

    def _write_outputs(self, record: dict, gains: np.ndarray, cost: float, source: str,
                       result: ga.GAResult, model_resp: Any, rec: Any, hybrid: list,
                       loop: Any, failure: str | None) -> None:
        """Write the figures, report.md, the parameter files and results.json."""
        s = self.settings
        from dcmotor_ros.outputs import hil_report
        hybrid_model = self.problem.simulate(np.array(
            [[r['gains'][n] for n in GAIN_NAMES] for r in hybrid])) if hybrid else None
        record['bag_skipped'] = []  # the pieces of the bag that cannot be read, one line each

        def skipped(text: str) -> None:
            record['bag_skipped'].append(text)
            self.log(f'warning: {text}')

        try:
            topics = bag_topics(self.bags[-1], warn=skipped)
        except BagError as exc:
            topics = {}
            skipped(str(exc))
        record['files'] = hil_report.write_outputs(s.output_dir, record, model_resp, rec, hybrid,
                                                   topics, hybrid_model, loop)
        record['files']['results.json'] = os.path.join(s.output_dir, 'results.json')
        record['files']['checkpoint'] = s.checkpoint
        if failure:  # no gains to offer: results.json and the report say why
            write_json(record['files']['results.json'], record)
            raise NoValidEvaluation(f'{failure}; no pid_controller.yaml written (results.json '
                                    f'and report.md in {s.output_dir} say what happened)')
        tuned = cfg.replace(self.controller, **dict(zip(GAIN_NAMES, (float(v) for v in gains))))
        header = [f'pid_controller parameters tuned by the ga_tuner (mode {s.mode}, objective '
                  f'{self.objective}, profile {s.profile}, seed {s.seed}):',
                  f'cost {cost:.6g} ({"live loop" if source == "hil" else "model"}) after '
                  f'{result.generations} generations, {result.evaluations} evaluations.',
                  'Load with `ros2 run dcmotor_ros pid_controller --ros-args --params-file '
                  'pid_controller.yaml`.']
        record['files']['pid_controller.yaml'] = write_params_file(
            os.path.join(s.output_dir, 'pid_controller.yaml'), tuned, header)
        record['files'][LOAD_SAFE] = write_params_file(
            os.path.join(s.output_dir, LOAD_SAFE), tuned, header[:2], load_safe=True)
        write_json(record['files']['results.json'], record)
