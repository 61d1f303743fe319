# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Start the HIL system as processes in an isolated ROS domain (what ``dcmotor hil`` runs).

:func:`isolated_env` picks a free ``ROS_DOMAIN_ID`` on this machine and sets
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, so the rigs and the tuner never meet a controller
elsewhere on the network; :func:`rig_commands` gives the two processes of one rig; a
:class:`Proc` is one of them, its output in a log file.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
from typing import Sequence

__all__ = ['free_domain_id', 'isolated_env', 'rig_commands', 'tuner_command', 'Proc',
           'package_root']

#: Domain ids usable with Fast DDS's default port mapping (7400 + 250 d + offsets < 32768).
DOMAINS = range(1, 102)


def package_root() -> str:
    """Return the directory that holds the ``dcmotor_ros`` package being run."""
    import dcmotor_ros
    return os.path.dirname(os.path.dirname(os.path.abspath(dcmotor_ros.__file__)))


def _bound_udp_ports() -> set[int]:
    ports = set()
    for name in ('/proc/net/udp', '/proc/net/udp6'):
        try:
            with open(name, encoding='ascii') as fh:
                next(fh)
                for line in fh:
                    local = line.split()[1]
                    ports.add(int(local.rsplit(':', 1)[1], 16))
        except (OSError, StopIteration, ValueError, IndexError):
            continue
    return ports


def free_domain_id(rng: random.Random | None = None) -> int:
    """
    Return a ROS domain id that no DDS participant on this machine is using.

    A domain is taken when a UDP port of its range (7400 + 250 d ... + 249, the RTPS port
    mapping) is bound; the candidates are tried in random order (``rng``).
    """
    rng = rng or random.Random()
    bound = _bound_udp_ports()
    candidates = list(DOMAINS)
    rng.shuffle(candidates)
    for d in candidates:
        base = 7400 + 250 * d
        if not any(base <= p < base + 250 for p in bound):
            return d
    raise RuntimeError('no free ROS domain id on this machine (all of 1..101 in use)')


def isolated_env(domain_id: int | None = None, network: bool = False,
                 base: dict | None = None) -> dict:
    """
    Environment of the processes of one HIL run.

    Parameters
    ----------
    domain_id : int, optional
        Use this domain (default: a free one).
    network : bool
        Allow discovery beyond this machine (``ROS_AUTOMATIC_DISCOVERY_RANGE`` left as the
        caller's, default SUBNET); otherwise LOCALHOST.
    base : dict, optional
        Environment to start from (default: ``os.environ``).

    """
    env = dict(os.environ if base is None else base)
    env['ROS_DOMAIN_ID'] = str(free_domain_id() if domain_id is None else domain_id)
    if not network:
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        env.pop('ROS_STATIC_PEERS', None)
    env.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    env['PYTHONUNBUFFERED'] = '1'
    root = package_root()
    env['PYTHONPATH'] = os.pathsep.join(p for p in (root, env.get('PYTHONPATH')) if p)
    return env


def rig_commands(namespace: str, lockstep: bool = True,
                 sim_params: str | None = None) -> list[tuple[str, list[str]]]:
    """
    Return ``(name, argv)`` of the simulator and the controller of one rig.

    In lockstep the controller runs on the simulation time (``use_sim_time``), so its watchdog
    counts simulated time and never fires while the loop waits; each rig's ``/clock`` is
    remapped into its namespace so that two rigs' clocks do not mix.  ``sim_params`` is a
    parameter file for the simulator (a rig of config/rigs/; its ``mode`` is overridden).
    """
    ns = '/' + namespace.strip('/')
    tag = ns.strip('/').replace('/', '_') or 'root'
    clock = ['-r', f'/clock:={ns.rstrip("/")}/clock'] if ns != '/' else []
    common = ['--ros-args', '-r', f'__ns:={ns}'] + clock
    params = ['--params-file', sim_params] if sim_params else []
    sim = [sys.executable, '-m', 'dcmotor_ros.motor_sim_node', *common, *params,
           '-p', f'mode:={"lockstep" if lockstep else "realtime"}']
    ctrl = [sys.executable, '-m', 'dcmotor_ros.pid_controller_node', *common]
    if lockstep:
        ctrl += ['-p', 'use_sim_time:=true']
    return [(f'motor_sim_{tag}', sim), (f'pid_controller_{tag}', ctrl)]


def tuner_command(params_file: str) -> list[str]:
    """Return the argv of the ga_tuner with a parameter file."""
    return [sys.executable, '-m', 'dcmotor_ros.ga_tuner_node', '--ros-args', '--params-file',
            params_file]


class Proc:
    """
    One process of the system, its output in ``log_path`` (never a pipe that could fill).

    Parameters
    ----------
    name : str
        Short name for messages.
    argv : sequence of str
        The command.
    env : dict
        Its environment.
    log_path : str
        File that receives stdout and stderr.

    """

    def __init__(self, name: str, argv: Sequence[str], env: dict, log_path: str) -> None:
        self.name = name
        self.argv = list(argv)
        self.log_path = log_path
        os.makedirs(os.path.dirname(log_path) or '.', exist_ok=True)
        self._log = open(log_path, 'w', encoding='utf-8')
        self.proc = subprocess.Popen(self.argv, env=env, stdout=self._log,
                                     stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     start_new_session=True)

    @property
    def pid(self) -> int:
        """Process id."""
        return self.proc.pid

    def alive(self) -> bool:
        """Whether the process still runs."""
        return self.proc.poll() is None

    def send(self, sig: int = signal.SIGINT) -> None:
        """Send ``sig`` if it still runs."""
        if self.alive():
            self.proc.send_signal(sig)

    def stop(self, sig: int = signal.SIGINT, timeout: float = 10.0) -> int:
        """Send ``sig``, wait up to ``timeout`` s, kill if needed; return the exit code."""
        self.send(sig)
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self._log.close()
        return self.proc.returncode

    def tail(self, lines: int = 15) -> str:
        """Return the last lines of the output."""
        try:
            with open(self.log_path, encoding='utf-8', errors='replace') as fh:
                return ''.join(fh.readlines()[-lines:])
        except OSError:
            return ''
