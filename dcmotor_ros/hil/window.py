# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The recorded window of one setpoint step: its first tick, its verdict, the cut.

The step's first tick is the one the first command computed with the new setpoint answers
(the controller publishes that setpoint with each command on ``controller/setpoint``),
whatever the command.  The verdict is the window's: the first sample in it beyond an abort
limit aborts the step, whether or not the safety supervisor was shown it in time (the recorder
takes one topic after another), and a breach after the horizon does not.  A window with samples
not lined up yet is waited for (repairs of lost samples) before it is called unfit.
"""

from __future__ import annotations

import time
from typing import Any, Callable

import numpy as np

from .errors import Interrupted, RigFault
from .link import HEARTBEAT_PERIOD, RigLink, STALL
from .recorder import Incomplete, RecordingError
from .safety import Breach

__all__ = ['StepWindow', 'REPAIR_WAIT']

#: Seconds to wait for the repair of samples missing from a recorded window.
REPAIR_WAIT = HEARTBEAT_PERIOD + 2.0


def first_with(sp: np.ndarray, setpoint: float) -> int | None:
    """
    Return the position in ``sp`` of the first ``setpoint``, -1 when there is none.

    None when a sample before it is not lined up yet (NaN): the answer is not known yet.
    """
    known = np.flatnonzero(~(sp != setpoint))  # the setpoint, or not lined up yet (NaN)
    if not known.size:
        return -1
    return None if np.isnan(sp[known[0]]) else int(known[0])


class StepWindow:
    """
    The window of one step to ``setpoint`` whose rest began at command position ``mark``.

    Parameters
    ----------
    link : RigLink
        The rig (its recorder, period, mode).
    samples : int
        Ticks of the horizon.
    mark : int
        Position in the command stream of the rest's first command.
    setpoint : float
        The step's setpoint.
    limits : tuple of float
        The step's abort limits (current A, velocity rad/s).
    envelope : dict
        The controller's envelope during the step (``trip_current``, ``trip_velocity``).
    check_rest : callable
        ``check_rest(ticks, k0, mark)``: raises when the loop was not at rest before ``k0``.

    """

    def __init__(self, link: RigLink, samples: int, mark: int, setpoint: float,
                 limits: tuple[float, float], envelope: dict[str, float],
                 check_rest: Callable[[Any, int, int], None]) -> None:
        self.link = link
        self.samples = samples
        self.mark = mark
        self.setpoint = setpoint
        self.limits = limits
        self.envelope = envelope
        self.check_rest = check_rest

    # -- the step's first command --------------------------------------------------------------

    def wait_first_applied(self, fired: Any) -> tuple[int, int]:
        """
        Wait for the first command from ``mark`` on computed with the setpoint.

        Returns
        -------
        position, ticks
            Its position in the command stream (-1 when the supervisor fired first: ``fired``
            set) and the ticks recorded when it was seen.

        """
        link = self.link
        rec = link.recorder
        cursor = [self.mark]
        found: list[int] = []
        hole: list[float] = []  # since when a command with the setpoint waits behind a hole

        def check() -> bool:
            sp = rec.applied_setpoints(cursor[0])
            at = first_with(sp, self.setpoint)
            if at is not None and at >= 0:
                found.append(cursor[0] + at)
                return True
            nan = np.flatnonzero(np.isnan(sp))  # not taken yet: look again from there
            if nan.size and np.any(sp[nan[0]:] == self.setpoint):
                # A setpoint sample before the step's command is missing: its repair comes
                # within REPAIR_WAIT s, or it is lost.
                hole.append(time.monotonic())
                if hole[-1] - hole[0] > REPAIR_WAIT:
                    raise link.failure(f"controller/setpoint: a sample before the step's "
                                       f'first command still missing after {REPAIR_WAIT:g} s')
            else:
                hole.clear()
            cursor[0] += int(nan[0]) if nan.size else sp.size
            return fired.is_set()

        link.until(check, f'a command of {link.controller} computed with the setpoint step',
                   stall=STALL + self.samples * link.period_ns * 1e-9)
        return (found[0] if found else -1), rec.count('motor/joint_states')

    def first_applied(self) -> int:
        """Return the position of the first command from ``mark`` on with the setpoint."""
        at = first_with(self.link.recorder.applied_setpoints(self.mark), self.setpoint)
        if at is None or at < 0:
            raise Incomplete("controller/setpoint: the step's first command not lined up yet")
        return self.mark + at

    # -- cutting -------------------------------------------------------------------------------

    def complete(self, cut: Callable[[Any], Any]) -> Any:
        """
        Cut the step's window once it is complete: ``cut(ticks)``.

        Samples the transport dropped reach the recorder when their writer repairs them (see
        :class:`~dcmotor_ros.hil.recorder.Incomplete`): wait up to ``REPAIR_WAIT`` s for them,
        recording on, before calling the recording unfit.
        """
        link = self.link
        deadline = time.monotonic() + REPAIR_WAIT
        while True:
            ticks = link.recorder.ticks_since_arm(link.lockstep)
            try:
                return cut(ticks)
            except Incomplete as exc:
                link.check_fault()
                if time.monotonic() > deadline:
                    raise link.failure(f'{exc} (still after waiting {REPAIR_WAIT:g} s for '
                                       'repairs)') from None
            if link.stop.wait(0.05):
                raise Interrupted('stopped')

    def _window(self, ticks: Any, k0: int, n: int) -> dict:
        try:
            return ticks.window(k0, n, self.link.period_ns, self.link.lockstep)
        except Incomplete:
            raise
        except RecordingError as exc:
            raise RigFault(str(exc)) from None

    def cut(self, ticks: Any, first: int) -> dict:
        """
        Find the step's first tick, check the rest before it, cut the window.

        The step's first tick is the one the first command computed with the new setpoint
        answers (position ``first`` in the command stream): the newest tick sampled before that
        command was published.  The window carries ``missed`` (a breach the supervisor was not
        shown in time) or ``latched`` (the controller's envelope latched), if so.
        """
        n_cmd = len(ticks.raw['motor/voltage_command'])
        if first < 0 or first >= n_cmd:
            raise RigFault('no response to the setpoint step recorded')
        k0 = ticks.tick_of_command(first)
        self.check_rest(ticks, k0, self.mark)
        cut = self._window(ticks, k0, self.samples)
        latched = self.cut_latched(ticks, cut, k0)
        missed = self.first_beyond(ticks, k0, self.samples)
        if missed is not None and (latched is None or missed[0] <= latched['latched']['tick']):
            cut['missed'] = missed[1]  # the supervisor's breach, not shown to it in time
            return cut
        return latched or cut

    def cut_latched(self, ticks: Any, cut: dict, k0: int) -> dict | None:
        """
        Cut a window at the tick the controller's envelope latched, if it did (else None).

        The supervisor did not fire (the rig's own envelope is tighter than the abort limits,
        or a sample the supervisor saw within them): the commands computed with the setpoint 0
        from a tick of the step on say the latch.  The cut window carries the breach as
        ``latched`` (as :meth:`cut_aborted`'s), the measured signal beyond the envelope named.
        """
        sp = ticks.values('controller/setpoint', slice(k0, k0 + len(cut['stamps'])))
        if not sp.size or sp[0] == 0.0:
            return None
        zero = np.flatnonzero(sp == 0.0)
        if not zero.size:
            return None
        kb = int(zero[0])
        envelope = self.envelope
        value, limit, name = float(cut['velocity'][kb]), envelope['trip_velocity'], 'velocity'
        if abs(cut['current'][kb]) > envelope['trip_current'] > 0:
            value, limit, name = float(cut['current'][kb]), envelope['trip_current'], 'current'
        unit = 'A' if name == 'current' else 'rad/s'
        out = ticks.window(k0, kb + 1, self.link.period_ns, self.link.lockstep)
        out['latched'] = {
            'reason': f'{self.link.controller}\'s envelope latched at tick {kb} of the step '
                      f'(measured {name} {value:.6g} {unit}, trip_{name} {limit:g} {unit}): '
                      'braked from that tick on',
            'tick': kb, 'latency': 1, 'value': value, 'limit': limit}
        return out

    def cut_aborted(self, ticks: Any, first: int, breach: Breach) -> tuple[dict, dict | None]:
        """
        Cut the step's window at the breach tick; return it and the breach record.

        The verdict is the window's: the first sample in it beyond an abort limit (the
        supervisor, shown one topic after another, may have seen a later one first), and none
        when the breach came after the horizon (the safe state came after the step).
        """
        rows = np.flatnonzero(ticks.index[breach.topic] == breach.row)
        if not rows.size:
            raise Incomplete(f'{breach.topic}: the breach sample not lined up yet')
        kb = int(rows[0])
        if first < 0:  # the breach was seen before the step's first command
            first = self.first_applied()
        if first >= len(ticks.raw['motor/voltage_command']):
            raise Incomplete("the step's first command not lined up yet")
        k0 = min(ticks.tick_of_command(first), kb)
        earlier = self.first_beyond(ticks, k0, kb - k0)
        if earlier is not None:
            k, breach = earlier
            kb = k0 + k
        if kb - k0 >= self.samples:
            self.link.log(f'{self.link.rig}: {breach.reason(kb - k0)}, after the horizon of '
                          f'{self.samples} ticks: the step itself stayed within the limits')
            cut = self.cut(ticks, first)
            cut.pop('missed', None)  # none: the window was searched above
            return cut, cut.pop('latched', None)
        self.check_rest(ticks, k0, self.mark)
        cut = self._window(ticks, k0, min(kb - k0 + 1, self.samples))
        # Row k holds the command the rig runs with from tick k + 1 on.
        sp = ticks.values('controller/setpoint', slice(kb, None))
        known = np.flatnonzero(~(sp != 0.0))  # 0, or not lined up yet (NaN)
        if known.size and np.isnan(sp[known[0]]):
            raise Incomplete('controller/setpoint: the safe state\'s setpoint not lined up yet')
        after = int(known[0]) + 1 if known.size else -1
        reason = breach.reason(kb - k0) + (f' (the safe state in effect {after} ticks later)'
                                           if after > 0 else '')
        return cut, {'reason': reason, 'tick': kb - k0, 'latency': after,
                     'value': breach.value, 'limit': breach.limit}

    def first_beyond(self, ticks: Any, k0: int, n: int) -> tuple[int, Breach] | None:
        """Return the first sample of the ticks ``k0 .. k0 + n - 1`` beyond an abort limit."""
        current, velocity = self.limits
        first = None
        for topic, limit in (('motor/velocity', velocity), ('motor/current', current)):
            v = ticks.values(topic, slice(k0, k0 + n))
            bad = np.flatnonzero(~(np.abs(v) <= limit) & ~np.isnan(v))
            if bad.size and (first is None or bad[0] < first[0]):
                k = int(bad[0])
                first = (k, Breach(topic, float(v[k]), limit, int(ticks.index[topic][k0 + k])))
        return first  # (its tick from k0, the breach)
