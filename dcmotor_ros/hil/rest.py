# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The rest a step starts from, and the check that it was there.

With the simulator's ``~/reset`` the loop is put exactly at rest (:meth:`Rest.exact`): the
controller held for the step at 0 V, the simulator reset.  A lockstep simulator with ``~/pause``
is reset with its time held (:meth:`Rest.release`), so the step's first tick is the reset's:
every step from rest meets the simulator's seeded noise from its start, as ``simulate()`` does,
and the same command gives the same recording twice.  Without the pause the motor is first
braked with the current loop on (:meth:`Rest.brake`).
Without ``~/reset`` (``reset_service: false``, a real rig) it is brought to rest by control
(:meth:`Rest.by_control`): the safe gains, setpoint 0, until velocity and current stay within
the rest tolerances for the settle time, then the controller's integrators reset.  Either way
the two ticks before the step must be within the tolerances (:meth:`Rest.check`).
"""

from __future__ import annotations

import contextlib
import math
import time
from typing import Any

import numpy as np

from dcmotor_ros.core.errors import DcMotorError

from .errors import RigFault
from .link import RigLink
from .recorder import Incomplete
from .safety import Safety

__all__ = ['Rest']


class Rest:
    """Bring one rig's loop to rest and check the rest of a recorded step."""

    def __init__(self, link: RigLink, safety: Safety) -> None:
        self.link = link
        self.safety = safety

    def _ticks(self, seconds: float) -> int:
        return int(math.ceil(seconds / (self.link.period_ns * 1e-9)))

    def exact(self, hold_time: bool = False) -> bool:
        """
        Put plant and controller exactly at rest, with the setpoint 0, held for the step.

        The motor is first braked with the current loop on and the setpoint 0 (:meth:`brake`:
        the gains under test, already set, brake within the controller's current limit).  The
        controller is then held for the step (``~/hold_for_step``): 0 V on every tick and its
        state at zero, so the simulator's reset is not undone by a command computed from the
        motion before it, and the gains under test do not answer the rest's sensor noise.  The
        step's setpoint releases the hold on the tick that receives it, from the zero state.

        With ``hold_time`` (a lockstep simulator with ``~/pause``) no tick runs between the
        motion and the reset: a few ticks with the setpoint 0, the simulated time held, the
        controller held for the step; the caller publishes the step's setpoint, then
        :meth:`release` resets the simulator and lets the held tick go, the step's first.  No
        braking is needed (no tick runs at 0 V on a turning motor).  Returns whether the time
        is held (False: the simulator was reset, or it has no pause).
        """
        link = self.link
        if hold_time:
            link.publish_setpoint(0.0)
            link.wait_commands(link.recorder.count('motor/voltage_command') + 3)
            # On any error (a rig process that died, no answer) the time runs on again: the
            # next attempt must not find the simulator held until its lease runs out.
            try:
                if self._hold_time():
                    link.trigger(link.params, 'hold_for_step')
                    return True
            except BaseException:
                self.abandon()
                raise
        self.brake()
        link.trigger(link.params, 'hold_for_step')
        link.wait_zero_commands()
        link.trigger(link.sim, 'reset')
        link.wait_commands(link.recorder.count('motor/voltage_command') + 2)
        return False

    def _hold_time(self) -> bool:
        """
        Hold the lockstep simulator's time at its next tick (``~/pause``); False if refused.

        The pause takes hold once the controller has answered the tick in flight: asked again
        (a renewal) until the simulator says it is paused at a tick, at most ``bound()`` s.
        """
        link = self.link
        answer = self._pause(True)
        if not answer.success:
            return False
        deadline = time.monotonic() + link.bound()
        while not answer.message.startswith('paused at tick'):
            if time.monotonic() > deadline:
                raise link.failure(f'{link.simulator}/pause true: the simulated time not held '
                                   f'after {link.bound():g} s (last answer: {answer.message!r})')
            link.check_fault()
            time.sleep(0.0005)
            answer = self._pause(True)
        return True

    def _pause(self, on: bool) -> Any:
        link = self.link
        return link.call(link.sim.switch, 'pause', on, interruptible=False)

    def release(self) -> None:
        """Reset the held simulator and let its held tick go: the step's first tick."""
        link = self.link
        try:
            link.trigger(link.sim, 'reset')
        finally:
            self.let_go()

    def let_go(self) -> None:
        """Let the held simulated time run on (``~/pause`` false); RigFault if refused."""
        answer = self._pause(False)
        if not answer.success:
            raise RigFault(f'{self.link.simulator}/pause false: {answer.message}')

    def abandon(self) -> None:
        """Let the time run on after an error between the hold and the step (best effort)."""
        with contextlib.suppress(DcMotorError):
            self.let_go()

    def brake(self) -> None:
        """
        Slow the motor with the current loop on and the setpoint 0, before the rest's hold.

        The hold commands 0 V: on a motor still turning that shorts its back-EMF (the paper's
        drive at 36.7 rad/s: towards 4.5 kA within its 74 ms armature time constant), and a
        bridge's overcurrent protection trips.  With the current loop on, the braking current
        stays within the controller's limit.  Waits for ``|velocity| <=
        rest_velocity_tolerance`` on two consecutive ticks, at most ``rest_timeout`` s of ticks
        (the hold follows all the same: the reset makes the rest exact).
        """
        sf, link = self.safety, self.link
        since = {'motor/velocity': link.recorder.count('motor/velocity')}
        link.publish_setpoint(0.0)
        link.wait_settled({'motor/velocity': sf.rest_velocity_tolerance}, since, 2,
                          self._ticks(sf.rest_timeout), f'{link.rig} braking to rest',
                          timeout=link.bound() + sf.rest_timeout)

    def by_control(self, safe_parameters: dict[str, float]) -> None:
        """
        Bring the loop to rest without ``~/reset``: safe gains, setpoint 0, settle, reset.

        Waits until ``|velocity| <= rest_velocity_tolerance`` and ``|current| <=
        rest_current_tolerance`` on ``rest_settle_time`` s of consecutive ticks, at most
        ``rest_timeout`` s of ticks; then resets the controller's integrators.

        Raises
        ------
        RigFault
            When the safe gains are refused or the loop does not settle in time.

        """
        sf, link = self.safety, self.link
        res = link.call(link.params.set_parameters_atomically, safe_parameters,
                        what='set_parameters_atomically (safe gains)')
        if not res.successful:
            raise RigFault(f'{link.controller}: safe gains refused: {res.reason}')
        rec = link.recorder
        rec.arm()
        try:
            link.publish_setpoint(0.0)

            def not_settled(last: dict) -> RigFault:
                return RigFault(
                    f'{link.rig}: not at rest after {sf.rest_timeout:g} s of control with '
                    f'the safe gains (waiting for |velocity| <= '
                    f'{sf.rest_velocity_tolerance:g} rad/s and |current| <= '
                    f'{sf.rest_current_tolerance:g} A for {sf.rest_settle_time:g} s; last '
                    f'{last["motor/velocity"]:.4g} rad/s, {last["motor/current"]:.4g} A)')

            link.wait_settled({'motor/velocity': sf.rest_velocity_tolerance,
                               'motor/current': sf.rest_current_tolerance},
                              {'motor/velocity': 0, 'motor/current': 0},
                              max(1, self._ticks(sf.rest_settle_time)),
                              self._ticks(sf.rest_timeout),
                              f'{link.rig} coming to rest with the safe gains',
                              timeout=link.bound() + sf.rest_timeout, on_timeout=not_settled)
            link.trigger(link.params, 'reset')
        finally:
            rec.disarm()

    def check(self, ticks: Any, k0: int, mark: int, exact: bool, held: bool = False) -> None:
        """
        Check the two ticks before ``k0``: recorded, setpoint 0, within the tolerances.

        ``mark``: the position of the rest's first command; ``exact``: the rest was
        :meth:`exact`.  After rest by control the current is not checked there: it was held
        within its tolerance while settling, but the integrators' reset and the gains under
        test answer the residual velocity error at once (a stiff set draws tens of amperes
        against 1 rad/s), and that is the state the step starts from.  ``held``: the time was
        held for the reset (:meth:`release`), so the step's first tick ``k0`` is the reset's
        (the first answered from ``mark`` on); its samples are checked, and the setpoint of the
        two ticks before it.

        Raises
        ------
        Incomplete
            When a sample of those ticks is not lined up yet.
        RigFault
            When the loop was not at rest.

        """
        u = ticks.values('motor/voltage_command')
        w = ticks.values('motor/velocity')
        i = ticks.values('motor/current')
        n_cmd = len(ticks.raw['motor/voltage_command'])
        k_rest = ticks.tick_of_command(mark) if mark < n_cmd else len(ticks)
        before = slice(max(k0 - 2, 0), k0)
        at = slice(k0, k0 + 1) if held else before  # the samples at rest
        sp = ticks.values('controller/setpoint', before)
        if np.isnan(u[before]).any() or np.isnan(w[at]).any() or \
                np.isnan(i[at]).any() or np.isnan(sp).any():
            raise Incomplete(f'samples missing before the setpoint step (tick {k0})')
        sf = self.safety
        if k0 - k_rest < (0 if held else 2) or np.any(sp != 0.0) or \
                np.any(np.abs(w[at]) > sf.rest_velocity_tolerance) or \
                exact and np.any(np.abs(i[at]) > sf.rest_current_tolerance):
            raise RigFault(f'the loop was not at rest before the setpoint step (tick {k0}: '
                           f'setpoint {sp.tolist()}, u {u[before].tolist()}, '
                           f'w {w[before].tolist()}, i {i[before].tolist()})')
