# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Supervise the processes of the HIL system: build their command lines, start, watch, stop.

The one supervisor of ``dcmotor hil`` and ``dcmotor bringup`` (``launch/hil.launch.py``
mirrors :func:`rig_commands`).  Every child leads a process group of its own, so
:meth:`Child.stop` signals the whole group and a terminal's Ctrl-C reaches it once; a child
dies with its parent (:mod:`dcmotor_ros.ros.lifetime`), which is why children are only started
from the main thread (the kernel's parent-death signal follows the forking thread).  A thread
per child waits on it, and an exit not asked for goes to :attr:`Supervisor.events` at once;
:meth:`Supervisor.serve` names it and restarts a rig's process, at most ``max_restarts`` times
per rig.  :func:`handle_signals` turns SIGINT, SIGTERM and SIGHUP into :class:`Signalled` in
the main thread; the command exits with :func:`exit_code` (130, 143, 129).  docs/faults.md.
"""

from __future__ import annotations

import contextlib
import os
import queue
import signal
import subprocess
import sys
import threading
from typing import Callable, Iterator, Mapping, Sequence

from dcmotor_ros.ros.lifetime import PARENT_ENV, STOP_SIGNALS

__all__ = ['STOP_SIGNALS', 'STOP_TIMEOUT', 'EXIT_TOPIC', 'Signalled', 'handle_signals',
           'exit_code', 'exit_text', 'parameter_args', 'rig_commands', 'tuner_command', 'Child',
           'Supervisor']

#: Seconds a child has to end after its stop signal before SIGKILL.
STOP_TIMEOUT = 10.0
#: Topic (in a rig's namespace, diagnostic_msgs/DiagnosticStatus) on which ``dcmotor hil`` says
#: that a process of the rig died, so the ga_tuner's runner of that rig drops its attempt.
EXIT_TOPIC = 'supervisor/process_exit'

NODES = {'motor_sim': 'dcmotor_ros.motor_sim_node',
         'pid_controller': 'dcmotor_ros.pid_controller_node'}


class Signalled(KeyboardInterrupt):
    """SIGINT, SIGTERM or SIGHUP came (``signum``): stop as Ctrl-C does."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def exit_code(exc: BaseException) -> int:
    """Return the exit code of a command ended by ``exc``: 128 + signal (130 for Ctrl-C)."""
    return 128 + getattr(exc, 'signum', signal.SIGINT)


@contextlib.contextmanager
def handle_signals() -> Iterator[None]:
    """
    Raise :class:`Signalled` in the main thread at the first SIGINT, SIGTERM or SIGHUP.

    Later signals are ignored while the command stops (its stop is bounded by the children's
    timeouts).  The previous handlers are restored on exit.
    """
    came: list[int] = []

    def on_signal(signum: int, frame: object) -> None:
        if not came:
            came.append(signum)
            raise Signalled(signum)

    previous = {s: signal.signal(s, on_signal) for s in STOP_SIGNALS}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def exit_text(code: int) -> str:
    """Say how a process ended, from its ``Popen.returncode``."""
    if code < 0:
        try:
            return f'killed by {signal.Signals(-code).name}'
        except ValueError:
            return f'killed by signal {-code}'
    return f'exited with code {code}'


def rig_commands(namespace: str, lockstep: bool = True, sim_params: str | None = None,
                 controller_params: str | None = None,
                 scheduling: Mapping[str, object] | None = None) -> list[tuple[str, list[str]]]:
    """
    Return ``(node, argv)`` of the simulator and the controller of one rig, simulator first.

    Parameters
    ----------
    namespace : str
        The rig's namespace (``'/'``, ``'rig1'`` or ``'/rig1/'`` alike).
    lockstep : bool
        Simulator in lockstep and controller on simulation time (``use_sim_time``, so its
        watchdog counts simulated time and never fires while the loop waits); else both in
        real time.  Each rig's ``/clock`` is remapped into its namespace, so two rigs' clocks
        do not mix.
    sim_params, controller_params : str, optional
        ``ros__parameters`` files of the two nodes (the flags above override them).
    scheduling : mapping, optional
        Values of :class:`~dcmotor_ros.core.config.SchedulingParams` for both nodes
        (``realtime_priority``, ``cpu_affinity``, ``lock_memory``), over the files' values.

    """
    ns = '/' + namespace.strip('/')
    out = []
    for node, module in NODES.items():
        ros = ['-r', f'__ns:={ns}']
        if ns != '/':
            ros += ['-r', f'/clock:={ns}/clock']
        params = sim_params if node == 'motor_sim' else controller_params
        if params:
            ros += ['--params-file', params]
        if node == 'motor_sim':
            ros += ['-p', f'mode:={"lockstep" if lockstep else "realtime"}']
        else:
            ros += ['-p', f'use_sim_time:={"true" if lockstep else "false"}']
        ros += parameter_args(scheduling or {})
        out.append((node, [sys.executable, '-m', module, '--ros-args', *ros]))
    return out


def parameter_args(values: Mapping[str, object]) -> list[str]:
    """Return ``-p name:=value`` arguments that rcl reads back as ``values`` (YAML)."""
    def text(value: object) -> str:
        if isinstance(value, bool):
            return 'true' if value else 'false'
        return f"'{value}'" if isinstance(value, str) else str(value)
    return [a for name, value in values.items() for a in ('-p', f'{name}:={text(value)}')]


def tuner_command(params_file: str) -> list[str]:
    """Return the argv of the ga_tuner with a parameter file."""
    return [sys.executable, '-m', 'dcmotor_ros.ga_tuner_node', '--ros-args', '--params-file',
            params_file]


class Child:
    """
    One supervised process, its output in a log file (never a pipe that could fill).

    Parameters
    ----------
    name : str
        What messages call it: the node, and the rig it belongs to (``motor_sim of /rig0``).
    argv : sequence of str
        The command.
    env : dict
        Its environment (``DCMOTOR_PARENT_PID`` is added).
    log_path : str, optional
        File that receives stdout and stderr (appended to on a restart); default: inherited.
    rig : str, optional
        The rig it belongs to, for the restart budget.
    on_exit : callable, optional
        ``on_exit(child, returncode)``, called from the child's waiter thread when it ends
        without :meth:`stop` having been called.

    """

    def __init__(self, name: str, argv: Sequence[str], env: dict, log_path: str | None = None,
                 rig: str | None = None,
                 on_exit: Callable[['Child', int], None] | None = None) -> None:
        self.name = name
        self.argv = list(argv)
        self.env = dict(env)
        self.log_path = log_path
        self.rig = rig
        self.on_exit = on_exit
        self.starts = 0
        self.proc: subprocess.Popen | None = None
        self._stopping = False
        self._exited = threading.Event()
        self.start()

    def start(self) -> None:
        """Start (or restart) the process, from the main thread."""
        if threading.current_thread() is not threading.main_thread():
            raise RuntimeError(f'{self.name}: children are started from the main thread '
                               '(their parent-death signal follows the forking thread)')
        env = dict(self.env, **{PARENT_ENV: str(os.getpid())})
        out = None
        if self.log_path:
            os.makedirs(os.path.dirname(self.log_path) or '.', exist_ok=True)
            out = open(self.log_path, 'a' if self.starts else 'w', encoding='utf-8')
        try:
            self.proc = subprocess.Popen(self.argv, env=env, stdout=out,
                                         stderr=subprocess.STDOUT if out else None,
                                         stdin=subprocess.DEVNULL, start_new_session=True)
        finally:
            if out is not None:
                out.close()  # the child has its own copy
        self.starts += 1
        self._stopping = False
        self._sent: set[int] = set()
        self._exited = threading.Event()
        threading.Thread(target=self._wait, args=(self.proc, self._exited), daemon=True,
                         name=f'wait {self.name}').start()

    def _wait(self, proc: subprocess.Popen, exited: threading.Event) -> None:
        code = proc.wait()
        exited.set()
        if not self._stopping and self.on_exit is not None and proc is self.proc:
            self.on_exit(self, code)

    @property
    def pid(self) -> int:
        """Process id."""
        return self.proc.pid

    @property
    def returncode(self) -> int | None:
        """Exit code (negative: the signal that killed it), None while it runs."""
        return self.proc.returncode if self._exited.is_set() else None

    def alive(self) -> bool:
        """Whether the process still runs."""
        return not self._exited.is_set()

    def wait(self, timeout: float | None = None) -> int | None:
        """Wait up to ``timeout`` s for the end; return the exit code (None if it runs)."""
        self._exited.wait(timeout)
        return self.returncode

    def send(self, sig: int = signal.SIGINT) -> None:
        """
        Send ``sig`` to its process group if it still runs (an exit asked for).

        Once per signal and start: a node takes a second stop signal for "now" (or, during
        the interpreter's finalization, dies of it), so a stop never repeats itself.
        """
        self._stopping = True
        if self.alive() and sig not in self._sent:
            self._sent.add(sig)
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self.proc.pid, sig)

    def stop(self, sig: int = signal.SIGINT, timeout: float = STOP_TIMEOUT) -> int:
        """Send ``sig``, wait up to ``timeout`` s, SIGKILL its group if needed; exit code."""
        self.send(sig)
        if not self._exited.wait(timeout):
            self.send(signal.SIGKILL)
            self._exited.wait()
        return self.proc.returncode

    def tail(self, lines: int = 15) -> str:
        """Return the last lines of the output."""
        try:
            with open(self.log_path or '', encoding='utf-8', errors='replace') as fh:
                return ''.join(fh.readlines()[-lines:])
        except OSError:
            return ''


class Supervisor:
    """
    The children of one command: started, watched, restarted, stopped in reverse order.

    Parameters
    ----------
    env : dict
        Environment of every child.
    log_dir : str, optional
        Directory of the children's log files (``<name>.log``); default: inherited output.
    max_restarts : int
        Restarts of the processes of one rig before it is left down.
    log : callable
        ``log(text)`` for deaths and restarts.

    """

    def __init__(self, env: dict, log_dir: str | None = None, max_restarts: int = 3,
                 log: Callable[[str], None] = print) -> None:
        self.env = env
        self.log_dir = log_dir
        self.max_restarts = max_restarts
        self.log = log
        self.children: list[Child] = []
        #: ``(child, returncode)`` of every exit that was not asked for, as it happens.
        self.events: queue.Queue = queue.Queue()
        self.restarts: dict[str, int] = {}
        #: ``callback(child, code, text)`` after each death that :meth:`serve` handled.
        self.on_death: list[Callable[[Child, int, str], None]] = []

    def start(self, name: str, argv: Sequence[str], rig: str | None = None,
              log_name: str | None = None) -> Child:
        """Start one child (from the main thread)."""
        path = (os.path.join(self.log_dir, f'{log_name or name}.log') if self.log_dir
                else None)
        child = Child(name, argv, self.env, path, rig=rig,
                      on_exit=lambda c, code: self.events.put((c, code)))
        self.children.append(child)
        return child

    def start_rig(self, rig: str, lockstep: bool, sim_params: str | None = None,
                  controller_params: str | None = None,
                  scheduling: Mapping[str, object] | None = None) -> list[Child]:
        """Start the simulator and the controller of ``rig`` (see :func:`rig_commands`)."""
        tag = rig.strip('/').replace('/', '_') or 'root'
        return [self.start(f'{node} of {"/" + rig.strip("/")}', argv, rig=rig,
                           log_name=f'{node}_{tag}')
                for node, argv in rig_commands(rig, lockstep, sim_params, controller_params,
                                               scheduling)]

    def wake(self) -> None:
        """Make :meth:`serve` return ``(None, None)`` (from any thread: a job is done)."""
        self.events.put((None, None))

    def serve(self, until: Callable[[Child, int], bool]) -> tuple[Child | None, int | None]:
        """
        Handle the children's deaths in the main thread until ``until(child, code)`` is true.

        A rig's process that dies is named in one line and restarted (at most
        ``max_restarts`` times per rig); the callbacks in :attr:`on_death` are told
        ``(child, code, text)``, ``text`` being that line.  Signals interrupt the wait
        (:func:`handle_signals`).

        Returns
        -------
        child, code
            The exit for which ``until`` was true, or ``(None, None)`` after :meth:`wake`.

        """
        while True:
            child, code = self.events.get()  # interrupted by a signal's exception
            if child is None or until(child, code):
                return child, code
            text = f'{child.name} (pid {child.pid}) {exit_text(code)}'
            if child.rig is not None:
                n = self.restarts.get(child.rig, 0)
                if n < self.max_restarts:
                    self.restarts[child.rig] = n + 1
                    text += f'; restarted ({n + 1}/{self.max_restarts} restarts of {child.rig})'
                    child.start()
                elif self.max_restarts:
                    text += f'; {child.rig} restarted {n} times already: left down'
            self.log(text)
            for callback in self.on_death:
                callback(child, code, text)

    def stop(self, sig: int = signal.SIGTERM, timeout: float = STOP_TIMEOUT) -> list[int]:
        """Stop every child, the last started first; return their exit codes (start order)."""
        for c in reversed(self.children):
            c.send(sig)
        codes = [c.stop(sig, timeout) for c in reversed(self.children)]
        return codes[::-1]
