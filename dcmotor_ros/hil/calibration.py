# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The ``calibrated`` mode of the ga_tuner: identify the live rig, tune its model, verify live.

It never reads the simulator's parameters; it starts from the nominal paper drive and learns
the rig from its responses, in rounds:

1. experiments: one recorded step per entry of ``calibration_steps``, with the safe gains;
2. identification from every recording so far (:func:`dcmotor_ros.core.identify.identify`);
3. the GA on the identified model, its noise estimated from the residuals;
4. verification of the best ``hybrid_top_k`` gain sets live;
5. another round while the live cost differs from the model cost by more than
   ``calibration_tolerance``, at most ``calibration_rounds`` times.

The picked gains are the best live-scored ones of every verification.  The method, its
settings and its report: docs/calibrated.md.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable, ContextManager, Protocol, Sequence

import numpy as np
import scipy.optimize

from dcmotor_ros.core import config as cfg
from dcmotor_ros.core import ga
from dcmotor_ros.core.controller import GAIN_NAMES
from dcmotor_ros.core.errors import IdentificationError
from dcmotor_ros.core.identify import DEFAULT_FREE, Identification, StepTest, identify, predict
from dcmotor_ros.core.objective import CONSTRAINT_OFFSET
from dcmotor_ros.core.problem import TuningProblem, widen_bounds
from dcmotor_ros.core.simulate import Scenario
from dcmotor_ros.outputs.files import gains_margins, margins_json

from . import settings as st
from .records import Evaluation, Recording

__all__ = ['Calibration', 'CalibrationHost', 'EXPERIMENT_GENERATION', 'VERIFY_GENERATION',
           'experiments', 'step_test', 'sensor_noise', 'adc_resolution', 'tuning_model',
           'verified_costs', 'realizations', 'expected_polish', 'Candidate',
           'MODEL_NOISE_SEED', 'NOISE_REALIZATIONS']

#: Times the bounds of one model's GA are widened at most (``widen_bounds``).
MAX_WIDENINGS = 6
#: Generation of the identification experiments in the bag and in ``live_evaluations``.
EXPERIMENT_GENERATION = -1
#: Generation of the verifications (the ``hybrid`` mode's re-scoring uses -1: its only live
#: stage).
VERIFY_GENERATION = -2
#: Seed of the sensor noise of the model the tuner's GA tunes: its own realization,
#: not a rig's (``motor_sim``'s default ``noise_seed`` is 0, and a lockstep rig replays its
#: noise after every reset: a model with the rig's seed would meet the very same samples).
MODEL_NOISE_SEED = 2 ** 31 - 1
#: Noise realizations of the model a verified candidate's model cost is the mean of (a noisy
#: rig's live cost is one draw of a spread the noise alone gives it).
NOISE_REALIZATIONS = 32
#: Sensor noise below this fraction of a signal's largest recorded value is none.
NOISE_FLOOR = 1e-6
#: Evaluations of the polish of the GA's best on the mean of those realizations (noisy models).
EXPECTED_POLISH_EVALUATIONS = 300


class CalibrationHost(Protocol):
    """
    What a calibration needs of the tuning job that runs it.

    The settings, the nominal plant, the controller read from the live rig (its gains are the
    safe gains), the scenario and objective of the run, the GA configuration, the counters and
    log; live scoring, the stop check, the checkpoint's meta data and the progress records.
    """

    settings: st.TunerSettings
    plant: cfg.PlantParams
    controller: cfg.ControllerParams
    scenario: Scenario
    objective: Any
    config: ga.GAConfig
    counts: dict
    log: Callable[[str], None]
    progress: Callable[[dict], None]

    def score_live(self, X: np.ndarray, generation: int, scenario: Scenario | None = None,
                   pick: bool = True) -> tuple[np.ndarray, list]:
        """Score ``X`` (N, 4) on the live rigs; ``pick``: an evaluation may be the best."""

    def check_stop(self) -> None:
        """Raise Interrupted when the job is stopped."""

    def checkpoint_meta(self) -> dict:
        """Return the meta data of the job's checkpoint."""

    def progress_entry(self, run: ga.GA, entry: dict) -> dict:
        """Return a generation's progress record."""

    def use_objective(self, objective: Any) -> None:
        """Score with ``objective`` from now on."""

    def paused(self) -> ContextManager[None]:
        """Hold the lockstep rigs' simulated time within the context (work on the model)."""


def experiments(steps: Sequence[float], setpoint: float, horizon: float) -> list[Scenario]:
    """
    Return the identification experiments: one setpoint step per fraction of ``setpoint``.

    Examples
    --------
    >>> [s.setpoint for s in experiments((1.0, -0.25), 40.0, 1.0)]
    [40.0, -10.0]

    """
    return [Scenario(setpoint=float(f) * setpoint, horizon=horizon) for f in steps]


def step_test(rec: Recording, gains: Sequence[float], controller: cfg.ControllerParams,
              scenario: Scenario, name: str) -> StepTest:
    """Return a live recording as a :class:`~dcmotor_ros.core.identify.StepTest`."""
    return StepTest(np.asarray(rec.velocity, float), np.asarray(rec.current, float),
                    np.asarray(rec.voltage, float), tuple(float(g) for g in gains),
                    controller, scenario, name)


@dataclasses.dataclass
class Candidate:
    """One gain set verified live: its model cost (identified model) and live outcome."""

    gains: np.ndarray
    model_cost: float
    evaluation: Evaluation
    recording: Recording | None
    round: int
    origin: str  # 'identified' or 'nominal'
    #: Relative standard deviation of one noise realization's cost on the model (0: noiseless).
    noise_spread: float = 0.0

    @property
    def live_cost(self) -> float | None:
        """Return the live cost, None when the evaluation was not valid."""
        return float(self.evaluation.cost) if self.evaluation.valid else None

    @property
    def gap(self) -> float | None:
        """Return (live - model) / model, None without a live cost."""
        if self.live_cost is None or not self.model_cost:
            return None
        return (self.live_cost - self.model_cost) / self.model_cost

    def within(self, tolerance: float) -> bool:
        """
        Whether the live cost agrees with the model's: ``|gap| <= tolerance + 2 noise_spread``.

        On a noisy rig one live run is one draw of the noise: a gap within twice the spread
        of the model's own realizations is the noise, not a model that is wrong.
        """
        return self.gap is not None and abs(self.gap) <= tolerance + 2.0 * self.noise_spread

    def to_dict(self) -> dict:
        """Return a JSON-ready row (the recording left out)."""
        ev = self.evaluation
        return {'gains': dict(zip(GAIN_NAMES, (float(v) for v in self.gains))),
                'model_cost': float(self.model_cost), 'hil_cost': self.live_cost,
                'gap': None if self.live_cost is None else self.live_cost - self.model_cost,
                'relative_gap': self.gap, 'noise_spread': self.noise_spread,
                'status': ev.status, 'reason': ev.reason, 'rig': ev.rig, 'round': self.round,
                'origin': self.origin}


class Calibration:
    """
    The calibrated mode's stages, run for a tuning job (a :class:`CalibrationHost`).

    The job provides the settings, the live scorer, the bag, the objective, the scenario, the
    controller (read from the live controller: its gains are the safe gains), the nominal plant,
    the GA configuration, the counters, logging, progress and the stop event.
    """

    def __init__(self, job: CalibrationHost) -> None:
        self.job = job
        s = job.settings
        self.nominal = job.plant
        given = st.parse_gains(s.safe_gains)  # the safe_gains setting, else the controller's
        self.safe_gains = np.array(given if given is not None else
                                   [getattr(job.controller, n) for n in GAIN_NAMES])
        self.scenarios = experiments(s.calibration_steps, s.setpoint, s.horizon)
        self.tests: list[StepTest] = []
        self.runs: list[dict] = []
        self.rounds: list[dict] = []
        self.candidates: list[Candidate] = []
        self.identification: Identification | None = None
        self.result: ga.GAResult | None = None
        self.problem: TuningProblem | None = None
        self.nominal_result: ga.GAResult | None = None
        self.noise: dict[str, float] = {}
        #: Per round, the sentences of the bounds widened for the identified model's GA.
        self.widened: list[list[str]] = []
        self.adc: tuple[int, float] | None = None

    # -- live ---------------------------------------------------------------------------------

    def _live(self, X: np.ndarray, generation: int, scenario: Scenario | None,
              purpose: str, round_: int) -> list[tuple[Evaluation, Recording | None]]:
        _, out = self.job.score_live(X, generation, scenario=scenario,
                                     pick=purpose == 'verification')
        for ev, _ in out:
            self.runs.append({**ev.to_dict(), 'purpose': purpose, 'round': round_,
                              'setpoint': float((scenario or self.job.scenario).setpoint)})
        return out

    def run_experiments(self) -> None:
        """Record the identification experiments with the safe gains."""
        job = self.job
        gains = self.safe_gains
        job.log(f'calibrated: {len(self.scenarios)} identification experiments with the safe '
                'gains kp={:.4g} ki={:.4g} kd={:.4g} wd={:.4g}'.format(*gains))
        for i, sc in enumerate(self.scenarios):
            job.check_stop()
            (ev, rec), = self._live(gains[None, :], EXPERIMENT_GENERATION, sc, 'experiment', 0)
            if ev.valid and rec is not None:
                self.tests.append(step_test(rec, gains, job.controller, sc,
                                            f'experiment {i} (step to {sc.setpoint:.4g} rad/s)'))
            job.log(f'calibrated: experiment {i}: step to {sc.setpoint:.4g} rad/s, {ev.status}'
                    + (f' ({ev.reason})' if ev.reason else ''))

    # -- model --------------------------------------------------------------------------------

    def _ga(self, plant: cfg.PlantParams, progress: bool
            ) -> tuple[ga.GAResult, TuningProblem, list[str]]:
        """
        Tune ``plant`` with the GA; widen a bound its best sits on and tune again.

        With ``widen_bounds``, at most :data:`MAX_WIDENINGS` times (a model run costs seconds,
        not live runs).  Returns the result, the problem of its bounds and the reasons of the
        bounds moved.
        """
        job = self.job
        bounds = job.settings.bounds_dict
        reasons: list[str] = []
        for run in range(MAX_WIDENINGS + 1):
            problem = TuningProblem(job.objective, plant, job.scenario, job.controller, bounds,
                                    job.settings.min_phase_margin)
            result = self._minimize(problem, progress)
            if not job.settings.widen_bounds:
                break
            wider, why = widen_bounds(result.x, bounds)
            if not why:
                break
            if run == MAX_WIDENINGS:
                job.log(f'calibrated: the model\'s best still sits on a bound after '
                        f'{MAX_WIDENINGS} widenings ({", ".join(w.split(":")[0] for w in why)}); '
                        'these bounds are kept (--bounds sets wider ones)')
                break
            bounds = wider
            reasons += why
            job.log('calibrated: ' + '; '.join(why) + '; the model is tuned again')
        return result, problem, reasons

    def _minimize(self, problem: TuningProblem, progress: bool) -> ga.GAResult:
        job = self.job
        counted = [problem.evaluations]

        def generation(run: ga.GA, entry: dict) -> None:
            job.counts['model'] += problem.evaluations - counted[0]
            counted[0] = problem.evaluations
            if progress:
                run.save(job.settings.checkpoint, job.checkpoint_meta())
                job.progress(job.progress_entry(run, entry))
            job.check_stop()

        job.check_stop()
        return ga.minimize(problem, job.config, np.random.default_rng(job.settings.seed),
                           callback=generation)

    def _identify(self, round_: int) -> Identification:
        """
        Identify the rig from every recording so far.

        Round 0 starts from the nominal drive and searches the command delay; a later round
        starts from the previous estimate with the delay found then (the verification
        recordings refine the continuous parameters; a delay is what the experiments show
        best, and the search costs one fit per value).
        """
        job = self.job
        job.log(f'calibrated: round {round_}: identifying the rig from {len(self.tests)} '
                'recordings')
        prev = self.identification
        if prev is None:
            result = identify(self.tests, self.nominal, DEFAULT_FREE, delays=self._delays())
        else:
            delay = prev.identified.get('command_delay')
            result = identify(self.tests, prev.params, DEFAULT_FREE,
                              delays=[int(delay)] if delay is not None else range(6))
        values = ', '.join(f'{k}={v:.5g}' for k, v in result.identified.items())
        fits = [f.velocity for f in result.fits]
        job.log(f'calibrated: round {round_}: {values}; velocity fit {min(fits):.1f} .. '
                f'{max(fits):.1f} %')
        return result

    def _delays(self) -> Sequence[int]:
        """
        Return the command delay to fit with: found by a quick fit of the step's onset.

        The full fit runs once per delay tried; instead every delay of 0 .. 5 ticks is tried
        on the first :data:`ONSET` s of the experiments only, with the parameters that shape
        the onset (inertia, resistance, motor constant) free and a few iterations, and the
        full fit runs with the delay that fits best.
        """
        if 'command_delay' not in cfg.field_specs(cfg.PlantParams):
            return range(1)
        onset = [onset_of(t, ONSET) for t in self.tests]
        quick = identify(onset, self.nominal, ('inertia', 'armature_resistance',
                                               'motor_constant', 'command_delay'),
                         delays=range(6), max_nfev=15)
        return [int(quick.identified['command_delay'])]

    def _model(self, ident: Identification) -> cfg.PlantParams:
        """Return the plant the GA tunes (:func:`tuning_model`), noting its noise and ADC."""
        model, self.noise, self.adc = tuning_model(ident.params, self.tests)
        return model

    def _fresh(self, X: np.ndarray, k: int) -> np.ndarray:
        """Return up to ``k`` rows of ``X`` not verified live yet."""
        seen = [c.gains for c in self.candidates]
        out = []
        for x in X:
            if not any(np.allclose(x, y, rtol=1e-9, atol=1e-12) for y in seen + out):
                out.append(x)
            if len(out) == k:
                break
        return np.array(out).reshape(-1, len(GAIN_NAMES))

    # -- the loop -----------------------------------------------------------------------------

    def run(self) -> None:
        """Experiments, then identify, tune, verify until the gap closes (or rounds run out)."""
        job = self.job
        s = job.settings
        self.run_experiments()
        if not self.tests:
            raise IdentificationError(f'calibrated: none of the {len(self.scenarios)} '
                                      'identification experiments gave a complete recording '
                                      '(see their reasons above)')
        with job.paused():
            self.nominal_result, _, _ = self._ga(self.nominal, progress=False)
        for round_ in range(s.calibration_rounds + 1):
            job.check_stop()
            with job.paused():  # the fits and the GA: the rigs wait, the cores are the model's
                self.identification = self._identify(round_)
                model = self._model(self.identification)
                job.use_objective(dataclasses.replace(
                    job.objective, noise_std=self.noise.get('velocity', 0.0)))
                self.result, self.problem, widened = self._ga(model, progress=True)
                polished = expected_polish(self.problem, self.result.x)
            self.widened.append(widened)
            pool = ga.top_k(self.result, len(self.result.population) + 1)
            if polished is not None:
                (x, before, after), pool = polished, np.vstack([polished[0], pool])
                job.log(f'calibrated: round {round_}: the GA\'s best polished on the mean of '
                        f'{NOISE_REALIZATIONS} noise realizations of the model: {before:.6g} -> '
                        f'{after:.6g} at [' + ','.join(f'{v:.6g}' for v in x) + ']')
            X = self._fresh(pool, s.hybrid_top_k)
            origins = ['identified'] * X.shape[0]
            if round_ == 0:
                extra = self._fresh(self.nominal_result.x[None, :], 1)
                if extra.shape[0] and not any(np.allclose(extra[0], x) for x in X):
                    X = np.vstack([X, extra])
                    origins.append('nominal')
            if X.shape[0] == 0:
                job.log(f'calibrated: round {round_}: the model\'s best gains are all verified '
                        'already; done')
                self.rounds.append(self._round_doc(round_, []))
                break
            model_costs, spreads = verified_costs(self.problem, X)
            out = self._live(X, VERIFY_GENERATION, None, 'verification', round_)
            new = [Candidate(X[i], float(model_costs[i]), ev, rec, round_, origins[i],
                             float(spreads[i])) for i, (ev, rec) in enumerate(out)]
            self.candidates += new
            doc = self._round_doc(round_, new)
            self.rounds.append(doc)
            job.log(f'calibrated: round {round_}: model {doc["model_cost"]:.6g}, live '
                    f'{_g(doc["live_cost"])}, gap {_pct(doc["gap"])}')
            job.progress({'stage': 'calibration', 'generation': round_,
                          'evaluations': len(self.runs), 'best': doc['live_cost'],
                          'best_gains': self.pick()[0].tolist(), 'eta_s': 0.0,
                          'counts': dict(job.counts)})
            if doc['within_tolerance']:
                break
            if round_ == s.calibration_rounds:
                job.log(f'calibrated: the gap is still above {_pct(s.calibration_tolerance)} '
                        f'after {round_ + 1} rounds; picking the best live gains')
                break
            for i, c in enumerate(new):
                if c.evaluation.valid and c.recording is not None:
                    self.tests.append(step_test(c.recording, c.gains, job.controller,
                                                job.scenario, f'verification {round_}.{i}'))

    def _round_doc(self, round_: int, new: list[Candidate]) -> dict:
        ident = self.identification
        valid = [c for c in new if c.live_cost is not None and c.origin == 'identified']
        best = min(valid, key=lambda c: c.live_cost) if valid else None
        return {'round': round_, 'recordings': len(self.tests),
                'identified': dict(ident.identified),
                'fit_percent': _fit_summary(ident),
                'ga_cost': float(self.result.cost), 'ga_evaluations': self.result.evaluations,
                'bounds': {k: list(v) for k, v in self.problem.bounds.items()},
                'bounds_widened': list(self.widened[-1]) if self.widened else [],
                'model_cost': None if best is None else best.model_cost,
                'live_cost': None if best is None else best.live_cost,
                'gap': None if best is None else best.gap,
                'noise_spread': None if best is None else best.noise_spread,
                'within_tolerance': best is not None and
                best.within(self.job.settings.calibration_tolerance),
                'candidates': [c.to_dict() for c in new]}

    # -- the outcome ---------------------------------------------------------------------------

    def picked(self) -> Candidate | None:
        """Return the verified candidate of the lowest live cost (None: none was valid)."""
        valid = [c for c in self.candidates if c.live_cost is not None]
        return min(valid, key=lambda c: c.live_cost) if valid else None

    def pick(self) -> tuple[np.ndarray, float | None, Recording | None]:
        """Return the best live-scored gains, their live cost and recording (the GA's if none)."""
        best = self.picked()
        if best is None:
            return np.asarray(self.result.x, float), None, None
        return np.asarray(best.gains, float), best.live_cost, best.recording

    def rows(self) -> list[dict]:
        """Verification rows with their recordings (for the model-vs-live figure)."""
        return [{**c.to_dict(), '_recording': c.recording} for c in self.candidates]

    def document(self) -> dict:
        """Return what ``results.json`` adds in calibrated mode."""
        ident = self.identification
        runs = self.runs
        attempts = sum(int(r['attempts']) for r in runs)
        nominal_gains = self.nominal_result.x
        nominal_live = [c for c in self.candidates if c.origin == 'nominal']
        est = ident.estimates
        picked = self.picked()
        gap = None if picked is None else picked.gap
        return {
            'converged': picked is not None and
            picked.within(self.job.settings.calibration_tolerance),
            'gap': gap, 'noise_spread': None if picked is None else picked.noise_spread,
            'noise_realizations': NOISE_REALIZATIONS,
            'calibration_tolerance': self.job.settings.calibration_tolerance,
            'bounds_used': {k: list(v) for k, v in self.problem.bounds.items()},
            'bounds_widened': [why for round_ in self.widened for why in round_],
            'live_evaluations': {
                'total': attempts, 'evaluations': len(runs),
                'experiments': sum(r['purpose'] == 'experiment' for r in runs),
                'verifications': sum(r['purpose'] == 'verification' for r in runs),
                'retries': attempts - len(runs), 'runs': runs},
            'identified': dict(ident.identified),
            'nominal_parameters': {k: getattr(self.nominal, k) for k in est},
            'identified_noise_std': dict(self.noise),
            'identified_adc': None if self.adc is None else {
                'adc_bits': self.adc[0], 'sensor_full_scale': self.adc[1]},
            'identified_uncertainty': {k: {'std': _finite(e.std),
                                           'ci95': [_finite(v) for v in e.ci95],
                                           'unit': e.unit, 'status': e.status,
                                           'reason': e.reason}
                                       for k, e in est.items()},
            'identification_skipped': dict(ident.skipped),
            'fit_percent': [{'name': f.name, 'velocity': f.velocity, 'current': f.current,
                             'fitted': f.fitted} for f in ident.fits],
            'calibration_rounds': list(self.rounds),
            'nominal_model': {
                'gains': dict(zip(GAIN_NAMES, (float(v) for v in nominal_gains))),
                'nominal_model_cost': float(self.nominal_result.cost),
                'identified_model_cost': float(self.problem.evaluate(nominal_gains[None])[0]),
                'margins': margins_json(gains_margins(self.problem.plants[0],
                                                      self.job.controller, nominal_gains)),
                'live_cost': nominal_live[0].live_cost if nominal_live else None},
            'safe_gains': dict(zip(GAIN_NAMES, (float(v) for v in self.safe_gains))),
        }


#: Seconds of each experiment the delay search fits (the onset of the step).
ONSET = 0.15


def onset_of(test: StepTest, seconds: float) -> StepTest:
    """Return the first ``seconds`` of a recording as a recording of its own."""
    dt = test.controller.dt
    n = min(test.scenario.samples(dt), int(round(seconds / dt)) + 1)
    sc = dataclasses.replace(test.scenario, horizon=(n - 1) * dt)
    return StepTest(test.velocity[:n], test.current[:n], test.voltage[:n], test.gains,
                    test.controller, sc, test.name)


def realizations(problem: TuningProblem) -> TuningProblem | None:
    """
    Return ``problem`` in expectation over its noise: the mean over its noise realizations.

    :data:`NOISE_REALIZATIONS` variants of ``problem``'s first plant, seeds from
    :data:`MODEL_NOISE_SEED` down; None on a noiseless plant.
    """
    plant = problem.plants[0]
    if not (plant.velocity_noise_std or plant.current_noise_std):
        return None
    variants = [cfg.replace(plant, noise_seed=MODEL_NOISE_SEED - j)
                for j in range(NOISE_REALIZATIONS)]
    return TuningProblem(dataclasses.replace(problem.objective, aggregate='mean'), variants,
                         problem.scenarios[0], problem.controller, problem.bounds,
                         problem.min_phase_margin)


def expected_polish(problem: TuningProblem, x0: np.ndarray
                    ) -> tuple[np.ndarray, float, float] | None:
    """
    Polish ``x0`` on the mean cost over the model's noise realizations (None: no noise).

    The GA tunes on one realization of the model's noise and fits its gains to that
    realization's samples (on the benchmark's noisy rig with the rig's own model, the GA's
    best on one seed is 0.29-1.1 % above the optimum in expectation; polished, 0.28-0.43 %);
    a live run meets another.  Nelder-Mead within the bounds,
    :data:`EXPECTED_POLISH_EVALUATIONS` evaluations of the mean over
    :data:`NOISE_REALIZATIONS`.  Returns the polished gains and the mean cost before and after.
    """
    expected = realizations(problem)
    if expected is None:
        return None
    x0 = np.clip(np.asarray(x0, float), expected.lower, expected.upper)
    before = float(expected.evaluate(x0[None])[0])
    res = scipy.optimize.minimize(
        lambda x: float(expected.evaluate(x[None])[0]), x0, method='Nelder-Mead',
        bounds=list(zip(expected.lower, expected.upper)),
        options={'maxfev': EXPECTED_POLISH_EVALUATIONS, 'xatol': 1e-6, 'fatol': 1e-10})
    x = np.clip(np.asarray(res.x, float), expected.lower, expected.upper)
    after = float(expected.evaluate(x[None])[0])
    return (x, before, after) if after < before else (x0, before, before)


def verified_costs(problem: TuningProblem, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the model cost of each candidate ``X`` (N, 4) and the relative spread of its noise.

    On a noiseless model (``problem``'s first plant) its cost and 0.  On a noisy one the mean
    and the relative standard deviation of its cost over :data:`NOISE_REALIZATIONS`
    realizations of the model's noise (seeds from :data:`MODEL_NOISE_SEED` down): the GA tunes
    on one of them, but a live run meets a realization of its own.
    """
    spread = realizations(problem)
    if spread is None:
        return problem.evaluate(X), np.zeros(X.shape[0])
    mean, rows = spread.evaluate_variants(X)
    std = rows.std(axis=1, ddof=1)
    # A penalty on some realization (unstable, a constraint) is no spread of the noise: no
    # allowance then, the gap must meet the tolerance alone.
    fair = (mean > 0) & np.all(rows < CONSTRAINT_OFFSET, axis=1)
    return mean, np.where(fair, std / np.where(fair, mean, 1.0), 0.0)


def tuning_model(plant: cfg.PlantParams, tests: Sequence[StepTest]
                 ) -> tuple[cfg.PlantParams, dict[str, float], tuple[int, float] | None]:
    """
    Return the plant the GA tunes: the identified ``plant`` with the measured sensor noise.

    And with the sensors' quantization when the recordings show one (:func:`adc_resolution`):
    a quantized loop can limit-cycle where a smooth model settles, so the GA must see it.
    (The fit itself runs without it: least squares needs a residual that moves with the
    parameters.)

    The objective scores the measured velocity, noise included: a model without the rig's
    noise would under-predict every live cost (by the ITAE of the noise alone) and the gap
    would never close.  The noise is estimated from the identification residuals
    (:func:`sensor_noise`), with the model's own seed (:data:`MODEL_NOISE_SEED`).

    Returns
    -------
    (PlantParams, dict, (int, float) or None)
        The model, the noise (``{'velocity': rad/s, 'current': A}``) and the ADC found.

    """
    known = cfg.field_specs(cfg.PlantParams)
    adc = adc_resolution(plant, tests)
    noise = sensor_noise(plant, tests, adc)
    extra: dict = {f'{k}_noise_std': v for k, v in noise.items() if f'{k}_noise_std' in known}
    if any(extra.values()) and 'noise_seed' in known:
        extra['noise_seed'] = MODEL_NOISE_SEED
    if adc and {'adc_bits', 'sensor_full_scale'} <= set(known):
        extra.update(adc_bits=adc[0], sensor_full_scale=adc[1])
    return (cfg.replace(plant, **extra) if extra else plant), noise, adc


def sensor_noise(plant: cfg.PlantParams, tests: Sequence[StepTest],
                 adc: tuple[int, float] | None = None) -> dict[str, float]:
    """
    Estimate the white measurement noise of velocity and current from the model residuals.

    The residual ``y - yhat`` of each recording against ``plant``'s simulation is model error
    (smooth, tick to tick) plus sensor noise (white); its first difference keeps the noise
    (variance ``2 sigma^2``) and all but removes the smooth part, and the median absolute
    deviation ignores the few ticks of a fast transient: ``sigma = 1.4826 MAD(diff(r)) /
    sqrt(2)``.  Values below :data:`NOISE_FLOOR` of the signal's scale are 0: a noiseless
    rig (what is left there is the fit's own residue, 1.4e-7 rad/s and 2e-6 A on the sticky
    rig, which would only cost the model's noise work for nothing).

    With an ADC (``adc``, as :func:`adc_resolution` finds it) the differences are multiples
    of its step ``q`` and their MAD is one of a few lattice values (0.37 rad/s for the laggy
    rig's 0.2 and 0.4 rad/s alike): the noise before the ADC (what the model adds before its
    own ADC) is then ``sigma^2 = var(diff(r)) / 2 - q^2 / 12`` (the quantization error
    uniform and white), the variance over the differences within 6 ``max(1.4826 MAD, q)`` of
    their median (the transients left out).

    Returns
    -------
    dict
        ``{'velocity': rad/s, 'current': A}``.

    """
    sim = predict(plant, tests)
    gains = {'velocity': plant.tacho_gain, 'current': plant.current_sensor_gain}
    out = {}
    for k, name in enumerate(('velocity', 'current')):
        d = np.concatenate([np.diff(getattr(t, name) - s[0, k]) for t, s in zip(tests, sim)])
        scale = max(float(np.max(np.abs(getattr(t, name)))) for t in tests)
        mad = 1.4826 * float(np.median(np.abs(d - np.median(d))))
        if adc is None:
            sigma = mad / np.sqrt(2.0)
        else:
            q = 2.0 * adc[1] / 2 ** adc[0] / gains[name]
            keep = np.abs(d - np.median(d)) <= 6.0 * max(mad, q)
            sigma = math.sqrt(max(float(np.var(d[keep])) / 2.0 - q * q / 12.0, 0.0))
        out[name] = sigma if sigma > NOISE_FLOOR * max(scale, 1.0) else 0.0
    return out


#: The sensor range the quantization is assumed over: the paper's sensors' 5 V.
NOMINAL_FULL_SCALE = 5.0


def adc_resolution(plant: cfg.PlantParams, tests: Sequence[StepTest],
                   full_scale: float = NOMINAL_FULL_SCALE) -> tuple[int, float] | None:
    """
    Find the quantization of the sensors from the recorded values, if they show one.

    Both sensors go through one ADC: in sensor volts (velocity times ``tacho_gain``, current
    times ``current_sensor_gain``) every recorded value is a multiple of one step, the LSB
    ``2 full_scale / 2^bits``.  With the range assumed at the nominal ``full_scale``, the bits
    follow; None when the values are not on such a lattice (an ideal sensor) or the bits come
    out fractional.

    Returns
    -------
    (int, float) or None
        ``(adc_bits, sensor_full_scale)``.

    """
    volts = np.concatenate([np.concatenate([t.velocity * plant.tacho_gain,
                                            t.current * plant.current_sensor_gain])
                            for t in tests])
    levels = np.unique(np.round(volts, 12))
    if levels.size < 3 or levels.size > volts.size // 4:
        return None
    lsb = float(np.min(np.diff(levels)))
    codes = levels / lsb
    if lsb <= 0 or np.max(np.abs(codes - np.round(codes))) > 1e-6:
        return None
    bits = math.log2(2.0 * full_scale / lsb)
    if abs(bits - round(bits)) > 1e-6 or not 1 <= round(bits) <= 32:
        return None
    return int(round(bits)), float(full_scale)


def _fit_summary(ident: Identification) -> dict:
    v = [f.velocity for f in ident.fits]
    i = [f.current for f in ident.fits]
    return {'velocity_min': float(min(v)), 'velocity_mean': float(np.mean(v)),
            'current_min': float(min(i)), 'current_mean': float(np.mean(i))}


def _g(x: Any) -> str:
    return 'n/a' if x is None else f'{x:.6g}'


def _pct(x: Any) -> str:
    return 'n/a' if x is None else f'{100 * x:.3g} %'


def _finite(x: float) -> float | None:
    """Return ``x``, or None when it is not finite (no interval: JSON has no NaN)."""
    return float(x) if x is not None and math.isfinite(x) else None
