# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
What one HIL evaluation leaves behind: the recorded response and the evaluation record.

A :class:`Recording` is the response of one rig to one setpoint step, one sample per control
tick, stamped with the rig's simulation time.  :meth:`Recording.response` turns it into the
core's :class:`~dcmotor_ros.core.simulate.Response`, so a live recording is scored by exactly the
objective code that scores the batch model.  :func:`check_recording` says why a recording is
not fit to be scored (a gap in the ticks, a lost sample, a wrong length); the runner retries
such an evaluation instead of scoring it.

An :class:`Evaluation` is the outcome: generation, individual, gains, cost, status, the metrics
and where its recording sits in the bag.  Nothing here imports rclpy.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from dcmotor_ros.core.simulate import Response

__all__ = ['Recording', 'Evaluation', 'check_recording', 'STATUSES']

#: ``valid``: scored on a complete recording; ``rejected``: the controller refused the gains or
#: the loop diverged with them (penalized, with its reason); ``failed``: no complete recording
#: within the retry budget; ``aborted``: the safety supervisor stopped the step at a sample
#: beyond an abort limit (penalized; the reason names the signal, value, limit and tick);
#: ``tripped``: the rig reported a fault (level ERROR on /diagnostics) during the step
#: (penalized, fault cleared).
STATUSES = ('valid', 'rejected', 'failed', 'aborted', 'tripped')


@dataclasses.dataclass
class Recording:
    """
    One rig's response to one setpoint step, tick by tick.

    Attributes
    ----------
    rig : str
        Namespace of the rig (``''`` for the root namespace, else ``'/rig0'``).
    stamps : ndarray of int64, shape (T,)
        Simulation time of each tick, ns.
    setpoint : ndarray, shape (T,)
        Setpoint in effect at each tick, rad/s.
    velocity, current, voltage : ndarray, shape (T,)
        ``motor/velocity`` (rad/s), ``motor/current`` (A) of each tick and the
        ``motor/voltage_command`` (V) the controller answered it with.
    position, velocity_true, effort : ndarray, shape (T,)
        From ``motor/joint_states``: shaft angle (rad), shaft velocity (rad/s), torque (N m).
    raw : dict, optional
        Serialized messages as received (topic relative name -> list of CDR bytes), written to
        the bag verbatim when present.

    """

    rig: str
    stamps: np.ndarray
    setpoint: np.ndarray
    velocity: np.ndarray
    current: np.ndarray
    voltage: np.ndarray
    position: np.ndarray
    velocity_true: np.ndarray
    effort: np.ndarray
    raw: dict | None = None

    @property
    def t(self) -> np.ndarray:
        """Time since the first tick, s, shape (T,)."""
        s = np.asarray(self.stamps, dtype=np.int64)
        return (s - s[0]).astype(float) * 1e-9 if s.size else np.empty(0)

    def __len__(self) -> int:
        return int(np.asarray(self.stamps).size)

    @classmethod
    def from_response(cls, resp: Response, row: int = 0, rig: str = '',
                      start_ns: int = 0) -> 'Recording':
        """Lay row ``row`` of a model Response out as a recording starting at ``start_ns``."""
        period = int(round(resp.dt * 1e9))
        n = resp.t.size
        nan = np.full(n, np.nan)
        return cls(rig=rig, stamps=start_ns + period * np.arange(n, dtype=np.int64),
                   setpoint=resp.reference[row].copy(), velocity=resp.velocity[row].copy(),
                   current=resp.current[row].copy(), voltage=resp.voltage[row].copy(),
                   position=nan, velocity_true=resp.velocity_true[row].copy(), effort=nan)

    def response(self, gains: Any = None) -> Response:
        """Return the recording as a one-row core Response (for objectives and plots)."""
        def row(a):
            return np.asarray(a, dtype=float)[None, :]

        g = np.full((1, 4), np.nan) if gains is None else np.asarray(gains, float).reshape(1, 4)
        return Response(t=self.t, velocity=row(self.velocity),
                        velocity_true=row(self.velocity_true), current=row(self.current),
                        voltage=row(self.voltage), reference=row(self.setpoint),
                        load_torque=np.zeros((1, len(self))), gains=g,
                        individual=np.zeros(1, dtype=int), variant=np.zeros(1, dtype=int))


def check_recording(rec: Recording, samples: int, period_ns: int) -> str:
    """
    Say why a recording cannot be scored, or return ``''`` when it is complete.

    Parameters
    ----------
    rec : Recording
        The recording.
    samples : int
        Expected number of ticks (the horizon's, t = 0 included).
    period_ns : int
        Expected tick period, ns.

    Returns
    -------
    str
        ``''``, or the first defect found: wrong length, non-monotonic or missing ticks (a gap
        of more than 1.5 periods), a non-finite sample.

    """
    n = len(rec)
    if n != samples:
        return f'{n} of {samples} ticks recorded'
    for name in ('setpoint', 'velocity', 'current', 'voltage'):
        a = np.asarray(getattr(rec, name))
        if a.shape != (samples,):
            return f'{name}: {a.size} of {samples} samples recorded'
        if not np.all(np.isfinite(a)):
            return f'{name}: non-finite sample'
    d = np.diff(np.asarray(rec.stamps, dtype=np.int64))
    if d.size and d.min() <= 0:
        return 'simulation time not increasing within the recording'
    if d.size and d.max() > 1.5 * period_ns:
        k = int(np.argmax(d))
        return f'gap of {d[k] / period_ns:.0f} ticks after tick {k}'
    return ''


@dataclasses.dataclass
class Evaluation:
    """
    The outcome of scoring one individual, on a rig or on the model.

    Attributes
    ----------
    generation, individual : int
        Generation (0 for the initial population; -1 outside the GA) and index within it.
    gains : tuple of 4 floats
        kp (V/V), ki (1/s), kd (s), wd (rad/s).
    cost : float
        The objective's cost (a penalty when rejected or failed).
    status : str
        One of :data:`STATUSES`.
    reason : str
        Why it was rejected or failed (the controller's reason, the recording's defect).
    rig : str
        Namespace of the rig (``'model'`` for the batch model).
    source : str
        ``'hil'`` or ``'model'``.
    attempts : int
        Recordings made (retries + 1).
    metrics : dict
        Step-response metrics of the recording (``step_info`` names), NaN when not reached.
    start_ns, end_ns : int
        Simulation time of the first and last tick of the recording in the bag, ns.
    samples : int
        Ticks in the recording.
    wall_s : float
        Wall time the evaluation took, s.
    initial_velocity : float
        Measured velocity at the step's first tick, rad/s (0 after an exact reset; within the
        rest tolerance after rest by control; NaN when nothing was recorded).
    breach_tick, end_tick : int
        Aborted: the tick of the breach and the recording's last tick, counted from the step's
        first tick (-1 otherwise).
    safe_tick : int
        Aborted: the first tick the rig ran with a command of the safe state (the controller's
        envelope or the supervisor's setpoint 0), counted from the step's first tick; the abort
        latency is ``safe_tick - breach_tick`` ticks (1: the command answering the breach
        sample itself was safe).  -1 otherwise or when not recorded.

    """

    generation: int
    individual: int
    gains: tuple
    cost: float
    status: str = 'valid'
    reason: str = ''
    rig: str = ''
    source: str = 'hil'
    attempts: int = 1
    metrics: dict = dataclasses.field(default_factory=dict)
    start_ns: int = 0
    end_ns: int = 0
    samples: int = 0
    wall_s: float = 0.0
    initial_velocity: float = math.nan
    breach_tick: int = -1
    end_tick: int = -1
    safe_tick: int = -1

    @property
    def valid(self) -> bool:
        """Whether the cost comes from a complete recording."""
        return self.status == 'valid'

    def to_dict(self) -> dict:
        """Return a JSON-ready dict (non-finite numbers as None)."""
        def clean(v):
            return None if isinstance(v, float) and not math.isfinite(v) else v

        d = dataclasses.asdict(self)
        d['gains'] = [float(g) for g in self.gains]
        d['metrics'] = {k: clean(float(v)) for k, v in self.metrics.items()}
        d['cost'] = clean(float(self.cost))
        d['initial_velocity'] = clean(float(self.initial_velocity))
        return d
