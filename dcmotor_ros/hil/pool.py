# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Score a population on several rigs at once: one individual per rig, retried when a rig fails.

Every rig has a worker thread per population; the workers take individuals from one queue, so
a fast rig takes more and a dead rig none.  An evaluation whose recording is unfit (a gap, a lost
sample, a rig that went away mid-step) goes back into the queue, to be taken by any rig, until
it has been tried ``max_retries + 1`` times; then it is recorded as *failed* and penalized, never
scored on a broken recording.  A rig that failed waits until its nodes are back (up to
``wait_timeout``) and works again; when no rig is left the run stops with
:class:`~dcmotor_ros.hil.errors.RigMissing`.
"""

from __future__ import annotations

import collections
import contextlib
import threading
from typing import Callable, Iterator, Sequence

import numpy as np

from dcmotor_ros.core.objective import PENALTY, Objective
from dcmotor_ros.core.simulate import Scenario
from dcmotor_ros.ros.client import STOP_CHECK

from .bag import BagWriter
from .records import Evaluation, Recording
from .errors import Cancelled
from .runner import Interrupted, RigFault, RigMissing, RigRunner

__all__ = ['RigPool']

#: Seconds between two renewals of a pause (a simulator's ``pause_lease`` must be longer).
PAUSE_RENEW = 5.0


class RigPool:
    """
    The live scorer of the tuning job: a set of rigs.

    Parameters
    ----------
    runners : sequence of RigRunner
        One per rig, ready (see :meth:`RigRunner.wait_ready`).
    max_retries : int
        Extra attempts of an evaluation after an unfit recording.
    stop : threading.Event
        Set to abort (the evaluation in flight is dropped, nothing half-written).
    log : callable
        ``log(text)`` for retries and rigs coming and going.
    cancel : threading.Event, optional
        Set to end the population after the evaluations in flight (no new one starts).

    """

    def __init__(self, runners: Sequence[RigRunner], max_retries: int,
                 stop: threading.Event, log: Callable[[str], None] = print,
                 cancel: threading.Event | None = None) -> None:
        self.runners = list(runners)
        self.cancel = cancel or threading.Event()
        self.max_retries = max_retries
        self.stop = stop
        self.log = log

    @property
    def rigs(self) -> list[str]:
        """Rig namespaces."""
        return [r.rig for r in self.runners]

    def evaluate(self, X: np.ndarray, generation: int, bag: BagWriter | None,
                 scenario: Scenario | None = None) -> list[tuple[Evaluation, Recording | None]]:
        """
        Score every row of ``X`` (N, 4) on the rigs, concurrently; results in row order.

        Each evaluation (and its recording) is written to ``bag`` as soon as it is final.
        ``scenario`` (setpoint, horizon) replaces the runners' own for these evaluations.

        Raises
        ------
        Interrupted
            When ``stop`` is set.
        Cancelled
            When ``cancel`` was set before every row was scored (those done are in the bag).
        RigMissing
            When every rig is gone for longer than its wait timeout.

        """
        X = np.atleast_2d(np.asarray(X, dtype=float))
        todo = collections.deque((i, 1, []) for i in range(X.shape[0]))
        results: list = [None] * X.shape[0]
        # Guards todo, results and in_flight; notified whenever an attempt ends (a result in,
        # a retry queued, an error), which is all an idle worker waits for.
        lock = threading.Condition()
        errors: list[BaseException] = []
        alive = {r.rig: True for r in self.runners}

        def finish(i: int, ev: Evaluation, rec: Recording | None, runner: RigRunner) -> None:
            if bag is not None:
                if rec is not None:
                    bag.write_recording(rec, runner.offered_qos())
                bag.write_evaluation(ev, ev.end_ns)
            results[i] = (ev, rec)

        in_flight = [0]

        def worker(runner: RigRunner) -> None:
            while True:
                with lock:
                    # Another rig's evaluation may still come back for a retry; the bound only
                    # serves to notice ``stop``.
                    while not todo and in_flight[0] and not self.stop.is_set():
                        lock.wait(STOP_CHECK)
                    if self.stop.is_set() or self.cancel.is_set() or not todo:
                        return
                    item = todo.popleft()
                    in_flight[0] += 1
                try:
                    if not self._attempt(runner, item, X, generation, todo, finish, lock,
                                         scenario):
                        return
                except BaseException as exc:  # noqa: BLE001 - re-raised in the caller
                    with lock:
                        errors.append(exc)
                        todo.clear()
                    return
                finally:
                    with lock:
                        in_flight[0] -= 1
                        lock.notify_all()
                if not runner.healthy:
                    try:
                        runner.wait_ready(self.stop)
                    except RigMissing as miss:
                        self.log(str(miss))
                        with lock:
                            alive[runner.rig] = False
                        return
                    except Interrupted:
                        return
                    except BaseException as exc:  # noqa: BLE001 - e.g. NotAController
                        with lock:
                            errors.append(exc)
                            todo.clear()
                        return

        threads = [threading.Thread(target=worker, args=(r,), name=f'rig{r.rig}', daemon=True)
                   for r in self.runners]
        for t in threads:
            t.start()
        for t in threads:
            while t.is_alive():
                t.join(timeout=0.1)
        if errors:
            raise errors[0]
        if self.stop.is_set():
            raise Interrupted('stopped')
        if self.cancel.is_set() and any(r is None for r in results):
            raise Cancelled(f'cancelled after {sum(r is not None for r in results)} of '
                            f'{len(results)} evaluations of generation {generation}')
        if any(r is None for r in results):
            gone = [rig for rig, ok in alive.items() if not ok]
            raise RigMissing(f'no rig left to evaluate on ({", ".join(gone)} gone)', gone)
        return results

    def _attempt(self, runner: RigRunner, item: tuple, X: np.ndarray, generation: int,
                 todo: collections.deque, finish: Callable, lock: threading.Condition,
                 scenario: Scenario | None = None) -> bool:
        """Run one attempt of one evaluation on ``runner``; False when interrupted."""
        i, attempt, reasons = item
        gains = X[i]
        try:
            ev, rec = runner.evaluate(gains, generation, i, attempt, scenario=scenario)
        except Interrupted:
            return False
        except RigFault as exc:
            reasons = reasons + [f'{runner.rig}: {exc}']
            if attempt > self.max_retries:
                ev = Evaluation(generation, i, tuple(gains.tolist()), PENALTY, status='failed',
                                reason='; '.join(reasons), rig=runner.rig, attempts=attempt,
                                start_ns=runner.last_stamp, end_ns=runner.last_stamp)
                self.log(f'evaluation {generation}/{i} failed after {attempt} attempts: '
                         f'{reasons[-1]}')
                with lock:
                    finish(i, ev, None, runner)
            else:
                self.log(f'evaluation {generation}/{i} on {runner.rig}: {exc}; retrying '
                         f'({attempt}/{self.max_retries})')
                with lock:
                    todo.append((i, attempt + 1, reasons))
            return True
        with lock:
            finish(i, ev, rec, runner)
        return True

    def take_outside_trips(self) -> dict[str, int]:
        """
        Return rig -> its trips outside any run's step since the last call (between populations).

        See :meth:`~dcmotor_ros.hil.runner.RigRunner.take_outside_trips`.
        """
        return {r.rig: r.take_outside_trips() for r in self.runners}

    def apply(self, gains: Sequence[float]) -> list[str]:
        """
        Set ``gains`` on every rig's controller to keep (one atomic call each); return problems.

        Each controller keeps the run's current limit and gets its own envelope back; its loop
        is braked to rest first (:meth:`~dcmotor_ros.hil.runner.RigRunner.brake_to_rest`).
        """
        problems = []
        for r in self.runners:
            r.brake_to_rest()
            ok, reason = r.set_gains(gains, step=False)
            if not ok:
                problems.append(f'{r.controller}: {reason}')
        return problems

    def use_objective(self, objective: Objective) -> None:
        """Score every evaluation from now on with ``objective`` (every rig's runner)."""
        for r in self.runners:
            r.objective = objective

    @contextlib.contextmanager
    def paused(self) -> Iterator[None]:
        """
        Hold the lockstep rigs' simulated time while the job works on the model only.

        The pause is renewed every :data:`PAUSE_RENEW` s (a simulator ends a pause nobody
        renews after its ``pause_lease``) and released on the way out, exception or not.
        """
        held = [r for r in self.runners if r.pause(True)]
        done = threading.Event()

        def renew() -> None:
            while not done.wait(PAUSE_RENEW):
                for r in held:
                    r.pause(True)

        thread = threading.Thread(target=renew, name='pause-renewal', daemon=True)
        thread.start()
        try:
            yield
        finally:
            done.set()
            thread.join()
            for r in held:
                r.pause(False)

    def restore(self) -> list[str]:
        """Give every rig's controller its safe gains, own limit and envelope back; problems."""
        return [p for p in (r.restore() for r in self.runners) if p]

    def close(self) -> None:
        """Stop the recorders."""
        for r in self.runners:
            r.close()
