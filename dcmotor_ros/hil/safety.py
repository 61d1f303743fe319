# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
What a live evaluation may do to a rig: the abort limits, the safe gains and the rest criteria.

:class:`Supervisor` checks every ``motor/velocity`` and ``motor/current`` sample of a step as
the recorder takes it; the first beyond its limit is a *breach*: the runner sets the safe gains
and setpoint 0 at once, the recording is cut there, and the evaluation ends ``aborted`` with
the signal, value, limit and tick.  :func:`abort_limits` derives the limits left at 0
(``abort_current`` 3 x the controller's ``current_limit``, ``abort_velocity``
max(3 |setpoint|, |setpoint| + 10 rad/s)); :func:`run_current_limit` lowers the controller's
limit to an ``abort_current`` below it.  An evaluation starts from rest within the rest
tolerances.  Why these limits, and the rest protocol with and without a reset service:
docs/ga_tuner.md.  Nothing here imports rclpy.
"""

from __future__ import annotations

import dataclasses
import threading
from typing import Any, Sequence

from .settings import PARAMETERS, parse_gains

__all__ = ['Safety', 'Breach', 'Supervisor', 'abort_limits', 'run_current_limit',
           'run_limit_parameters',
           'LIMIT_SHARE']

#: Factor over the controller's current_limit of the derived ``abort_current``.
CURRENT_MARGIN = 3.0
#: Share of a given ``abort_current`` that the controller's current limit is lowered to: the
#: limit holds within 5 %, so the supervisor's current check does not fire on the limit itself.
LIMIT_SHARE = 0.9
#: Factor over |setpoint| and floor above it (rad/s) of the derived ``abort_velocity``.
VELOCITY_FACTOR, VELOCITY_FLOOR = 3.0, 10.0


def abort_limits(abort_current: float, abort_velocity: float, current_limit: float,
                 setpoint: float) -> tuple[float, float]:
    """
    Return the (current A, velocity rad/s) abort limits, a value <= 0 meaning derived.

    The derived current limit is 3 x the controller's ``current_limit``: the controller holds
    the armature current within 1.05 x its limit for every gain set of
    ``bench/bench_safety.py`` (docs/controller.md), so three times it means the current loop
    has lost control.  A rig whose current sensor saturates below that (5 V full scale: 523 A)
    needs an explicit ``abort_current`` below the full scale for the check to fire.  The
    derived velocity limit, max(3 |setpoint|, |setpoint| + 10 rad/s), stops a response beyond
    200 % overshoot; the 10 rad/s floor keeps small identification steps from aborting on noise.

    Examples
    --------
    >>> abort_limits(0.0, 0.0, 523.0, 36.652)
    (1569.0, 109.956)
    >>> abort_limits(50.0, -1.0, 523.0, 2.0)
    (50.0, 12.0)

    """
    cur = abort_current if abort_current > 0 else CURRENT_MARGIN * current_limit
    vel = abort_velocity if abort_velocity > 0 else max(VELOCITY_FACTOR * abs(setpoint),
                                                        abs(setpoint) + VELOCITY_FLOOR)
    return float(round(cur, 9)), float(round(vel, 9))


def run_current_limit(abort_current: float, current_limit: float) -> float:
    """
    Return the controller's current limit for a run, A: lowered below a given abort current.

    Examples
    --------
    >>> run_current_limit(300.0, 523.0)
    270.0
    >>> run_current_limit(0.0, 523.0), run_current_limit(1000.0, 523.0)
    (523.0, 523.0)

    """
    if abort_current > 0:
        return float(min(current_limit, round(LIMIT_SHARE * abort_current, 9)))
    return float(current_limit)


def run_limit_parameters(abort_current: float, current_limit: float,
                         current_slew_rate: float) -> dict[str, float]:
    """
    Return the controller parameters a run changes to lower its current limit ({} if none).

    The slew rate of the current reference is scaled with the limit, so the law keeps its
    shape: at a fixed slew rate a lower limit is reached in fewer ticks and overshot more
    (docs/controller.md measures both).

    Examples
    --------
    >>> run_limit_parameters(300.0, 523.0, 20000.0)
    {'current_limit': 270.0, 'current_slew_rate': 10325.047801147}
    >>> run_limit_parameters(0.0, 523.0, 20000.0)
    {}

    """
    limit = run_current_limit(abort_current, current_limit)
    if limit == current_limit:
        return {}
    return {'current_limit': limit,
            'current_slew_rate': float(round(current_slew_rate * limit / current_limit, 9))}


@dataclasses.dataclass(frozen=True)
class Safety:
    """
    The supervisor's and the rest's settings (docs/ga_tuner.md; units in the names).

    Attributes
    ----------
    abort_current : float
        A; <= 0: derived from the controller's current_limit.
    abort_velocity : float
        rad/s; <= 0: derived from the setpoint.
    safe_gains : tuple of 4 floats or None
        kp, ki, kd, wd set on a breach and for rest by control; None: the controller's gains
        when the runner first sees it.
    rest_velocity_tolerance : float
        rad/s.
    rest_current_tolerance : float
        A.
    rest_settle_time : float
        s of simulation time the loop must stay within the tolerances.
    rest_timeout : float
        s of simulation time rest by control may take before the attempt fails (retried).

    """

    abort_current: float = PARAMETERS['abort_current'][0]
    abort_velocity: float = PARAMETERS['abort_velocity'][0]
    safe_gains: tuple | None = None
    rest_velocity_tolerance: float = PARAMETERS['rest_velocity_tolerance'][0]
    rest_current_tolerance: float = PARAMETERS['rest_current_tolerance'][0]
    rest_settle_time: float = PARAMETERS['rest_settle_time'][0]
    rest_timeout: float = PARAMETERS['rest_timeout'][0]

    @classmethod
    def from_settings(cls, s: Any) -> 'Safety':
        """Take the fields from a :class:`~dcmotor_ros.hil.settings.TunerSettings`."""
        return cls(abort_current=s.abort_current, abort_velocity=s.abort_velocity,
                   safe_gains=parse_gains(s.safe_gains),
                   rest_velocity_tolerance=s.rest_velocity_tolerance,
                   rest_current_tolerance=s.rest_current_tolerance,
                   rest_settle_time=s.rest_settle_time, rest_timeout=s.rest_timeout)

    def at_rest(self, velocity: float, current: float) -> bool:
        """Whether one tick's measurements are within the rest tolerances."""
        return abs(velocity) <= self.rest_velocity_tolerance and \
            abs(current) <= self.rest_current_tolerance


@dataclasses.dataclass(frozen=True)
class Breach:
    """The first sample beyond its abort limit: topic, value, limit, its row in the stream."""

    topic: str
    value: float
    limit: float
    row: int

    def reason(self, tick: int) -> str:
        """One line for the evaluation record."""
        unit = 'A' if self.topic.endswith('current') else 'rad/s'
        return (f'{self.topic} {self.value:.6g} {unit} beyond the abort limit {self.limit:g} '
                f'{unit} at tick {tick} of the step: safe gains and setpoint 0 set')


class Supervisor:
    """
    Check samples against the abort limits while armed; act once on the first breach.

    Parameters
    ----------
    on_breach : callable
        ``on_breach(breach)``, called once, from the thread that calls :meth:`check` (the
        recorder's take thread): it must not block.

    """

    def __init__(self, on_breach: Any) -> None:
        self._on_breach = on_breach
        self._lock = threading.Lock()
        self._limits: dict[str, float] = {}
        self._rows: dict[str, int] = {}
        self.breach: Breach | None = None
        self.fired = threading.Event()

    def arm(self, current: float, velocity: float) -> None:
        """Start watching with these limits (A, rad/s); forget any earlier breach."""
        with self._lock:
            self.breach = None
            self.fired.clear()
            self._rows = {}
            self._limits = {'motor/current': current, 'motor/velocity': velocity}

    def disarm(self) -> None:
        """Stop watching (the breach, if any, stays readable)."""
        with self._lock:
            self._limits = {}

    def rows(self, topic: str) -> int:
        """Return the stream rows of ``topic`` handed to :meth:`check` so far (0 if none)."""
        return self._rows.get(topic, 0)

    def check(self, topic: str, values: Sequence[float], first_row: int) -> None:
        """Check the samples of ``topic`` taken at stream rows ``first_row``, ... in order."""
        try:
            self._check(topic, values, first_row)
        finally:
            self._rows[topic] = first_row + len(values)

    def _check(self, topic: str, values: Sequence[float], first_row: int) -> None:
        limit = self._limits.get(topic)
        if limit is None or self.breach is not None:
            return
        for k, v in enumerate(values):
            if not abs(v) <= limit:  # NaN counts as a breach too
                with self._lock:
                    if self.breach is not None or not self._limits:
                        return
                    self.breach = Breach(topic, float(v), limit, first_row + k)
                self._on_breach(self.breach)
                self.fired.set()
                return
