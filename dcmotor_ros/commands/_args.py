# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The argument helpers every ``dcmotor`` subcommand shares.

:class:`UsageError` is the error of a bad flag or value (``dcmotor`` prints it on one line and
exits with code 2); :func:`number` builds the argparse ``type=`` of a numeric flag;
:func:`check_outputs` refuses, before any work starts, an output path the command could not
write or that holds an earlier run's results.  Every message names the flag (argparse prefixes
``argument --flag:``), the value given and the rule it breaks, e.g. ``argument --population:
must be >= 4, got '2'``.

This module starts with ``_``: it is not a subcommand (see ``cli.build_parser``).
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
from typing import Callable, Mapping, Sequence

from dcmotor_ros.core import config as cfg
from dcmotor_ros.core.controller import GAIN_NAMES
from dcmotor_ros.core.errors import ConfigError, DcMotorError
from dcmotor_ros.core.simulate import ARRAYS, memory_bytes

__all__ = ['add_scheduling_arguments', 'scheduling_overrides', 'UsageError', 'number', 'finite',
           'check_gains', 'check_memory', 'available_memory', 'size_text', 'Given', 'given',
           'add_overwrite_argument', 'check_outputs', 'EARLIER_RESULTS', 'MIN_FREE']

#: What a run of a ``dcmotor`` command leaves in its ``--out`` directory: a directory that
#: holds one of these holds an earlier run's results, which a new run there would overwrite.
EARLIER_RESULTS = ('results.json', 'result.json', 'checkpoint.json', 'bag', 'report.md',
                   'identify.json', 'identified.yaml')
#: Bytes that must be free where a command writes (its reports, figures and JSON files).
MIN_FREE = 1 << 20


class UsageError(DcMotorError, ValueError):
    """A flag or value given on the command line is invalid (exit code 2)."""


def number(kind: Callable = float, low: float | None = None,
           strict: bool = False, high: float | None = None) -> Callable[[str], float]:
    """
    Return an argparse ``type=`` that parses a finite ``kind`` (int or float) within bounds.

    Parameters
    ----------
    kind
        ``int`` or ``float``.
    low
        The lower bound, or None for any finite value.
    strict
        True: the value must be > ``low``; False: >= ``low``.
    high
        The upper bound (inclusive), or None for none.

    Returns
    -------
    Callable[[str], float]
        The parser; it raises :class:`argparse.ArgumentTypeError` naming the value and the rule.

    Examples
    --------
    >>> number(int, 4)('10')
    10
    >>> number(int, 0, high=232)('999')
    Traceback (most recent call last):
    argparse.ArgumentTypeError: must be >= 0 and <= 232, got '999'

    """
    what = 'an integer' if kind is int else 'a number'
    rules = [] if low is None else [f'{">" if strict else ">="} {low:g}']
    rules += [] if high is None else [f'<= {high:g}']
    rule = ' and '.join(rules) or 'finite'

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'not {what}: {text!r}') from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f'must be finite, got {text!r}')
        if (low is not None and (value <= low if strict else value < low)) or \
                (high is not None and value > high):
            raise argparse.ArgumentTypeError(f'must be {rule}, got {text!r}')
        return value
    parse.__name__ = kind.__name__  # argparse names the type in its own messages
    return parse


#: Any finite float.
finite = number(float)


def check_gains(flag: str, gains: Sequence[float]) -> tuple[float, ...]:
    """
    Check a gain set (kp, ki, kd, wd) with the pid_controller's own rules.

    Raises
    ------
    UsageError
        Naming ``flag``, the gain, its value and the rule (``--gains: wd: must be a finite
        number > 0, got 0.0``).

    """
    try:
        return tuple(cfg.check_value(cfg.ControllerParams, n, float(g))
                     for n, g in zip(GAIN_NAMES, gains))
    except ConfigError as exc:
        raise UsageError(f'{flag}: {exc}') from None


def available_memory() -> int:
    """Return the bytes of memory available to a new allocation (``MemAvailable``)."""
    try:
        with open('/proc/meminfo', encoding='ascii') as fh:
            for line in fh:
                if line.startswith('MemAvailable:'):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf('SC_AVPHYS_PAGES') * os.sysconf('SC_PAGE_SIZE')


def size_text(n: float) -> str:
    """Write a byte count with a binary prefix: ``'7.28 TiB'``."""
    for unit in ('B', 'KiB', 'MiB', 'GiB', 'TiB', 'PiB'):
        if abs(n) < 1024 or unit == 'PiB':
            return f'{n:.3g} {unit}'
        n /= 1024
    return f'{n:.3g} PiB'  # pragma: no cover - the loop returns


def check_memory(what: str, rows: int, samples: int, available: int | None = None) -> None:
    """
    Refuse a simulation that cannot fit in memory, before it starts.

    Parameters
    ----------
    what
        The flags that set the size, with their values (``'--horizon 1e+09 s'``).
    rows, samples
        Responses simulated at once and samples of each.
    available
        Bytes available; default :func:`available_memory`.

    Raises
    ------
    UsageError
        One line: ``what``, the bytes needed (``ARRAYS`` float64 arrays of rows x samples) and
        the bytes available.

    """
    need = memory_bytes(rows, samples)
    have = available_memory() if available is None else available
    if need > have:
        raise UsageError(f'{what}: needs {size_text(need)} ({ARRAYS} arrays of {rows} x '
                         f'{samples} samples of 8 bytes), more than the {size_text(have)} of '
                         'memory available')


def setting(schema: type, name: str) -> Callable[[str], object]:
    """
    Return an argparse ``type=`` for the parameter ``name`` of a schema dataclass.

    The text is read as the parameter's type and checked against its declared rule
    (:func:`~dcmotor_ros.core.config.check_value`): a flag and the node parameter it sets
    refuse the same values with the same words.
    """
    kind = cfg.field_specs(schema)[name]['type']

    def parse(text: str) -> object:
        try:
            value = kind(text) if kind in (int, float) else text
        except ValueError:
            raise argparse.ArgumentTypeError(
                f'{name}: must be {"an integer" if kind is int else "a number"}, got {text!r}'
            ) from None
        try:
            return cfg.check_value(schema, name, value)
        except ConfigError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    parse.__name__ = name  # argparse names the type in its own messages
    return parse


class Given(argparse.Action):
    """
    Store a flag's value, as ``store`` does, and note that it was given (see :func:`given`).

    For the flags whose default is a real value, so that a run can tell ``--seed 0`` from no
    ``--seed`` (``dcmotor hil --resume`` refuses flags that contradict the checkpoint).
    """

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values, option_string: str | None = None) -> None:  # noqa: D102
        setattr(namespace, self.dest, values)
        if not isinstance(getattr(namespace, '_given', None), dict):
            namespace._given = {}
        namespace._given[self.dest] = option_string


def given(args: argparse.Namespace) -> dict[str, str]:
    """Return ``{dest: the option string used}`` of the :class:`Given` flags on the line."""
    return dict(getattr(args, '_given', None) or {})


def add_overwrite_argument(parser: argparse.ArgumentParser) -> None:
    """Add ``--overwrite``: write into an ``--out`` that holds an earlier run's results."""
    parser.add_argument('--overwrite', action='store_true',
                        help='write into an --out directory that holds the results of an '
                        'earlier run (refused without it)')


def _writable_dir(flag: str, path: str, where: str) -> None:
    """Refuse ``path`` unless files can be written in directory ``where`` (made as needed)."""
    base = os.path.abspath(where)
    while not os.path.lexists(base):
        base = os.path.dirname(base)
    if not os.path.isdir(base):
        raise UsageError(f'{flag}: {path}: {base} is not a directory')
    try:  # the kernel's answer (root, read-only and immutable included), leaving nothing
        fd, probe = tempfile.mkstemp(prefix='.dcmotor-probe-', dir=base)
        os.close(fd)
        os.remove(probe)
    except OSError as exc:
        raise UsageError(f'{flag}: {path}: cannot write in {base} ({exc.strerror})') from None
    vfs = os.statvfs(base)
    free = vfs.f_bavail * vfs.f_frsize
    if free < MIN_FREE:
        raise UsageError(f'{flag}: {path}: only {size_text(free)} free in {base} (at least '
                         f'{size_text(MIN_FREE)} needed)')


def check_outputs(out: str | None, files: Mapping[str, str | None] | None = None, *,
                  overwrite: bool = False, resume: str | None = None,
                  out_flag: str = '--out') -> None:
    """
    Refuse every output path a command would write, before any work or process starts.

    Parameters
    ----------
    out
        The results directory (created as needed), or None.
    files
        ``{flag: path}`` of the files written besides (None: not given).
    overwrite
        Allow an ``out`` that holds an earlier run's results (:data:`EARLIER_RESULTS`).
    resume
        The checkpoint a resumed run continues: an ``out`` that holds it is its own run's.
    out_flag
        The flag that names ``out``.

    Raises
    ------
    UsageError
        One line naming the flag and the path: a directory that is a file, a path under a file,
        a place where no file can be created (read-only, immutable, no permission), less than
        :data:`MIN_FREE` bytes free, or an earlier run's results in ``out``.

    """
    if out is not None:
        if os.path.lexists(out) and not os.path.isdir(out):
            raise UsageError(f'{out_flag}: {out} exists and is not a directory')
        _writable_dir(out_flag, out, out)
        found = [n for n in EARLIER_RESULTS if os.path.lexists(os.path.join(out, n))]
        own = resume is not None and \
            os.path.realpath(os.path.dirname(os.path.abspath(resume))) == os.path.realpath(out)
        if found and not overwrite and not own:
            raise UsageError(f'{out_flag}: {out} holds the results of an earlier run '
                             f'({", ".join(found)}): give another directory, or --overwrite')
    for flag, path in (files or {}).items():
        if path is None:
            continue
        if os.path.isdir(path):
            raise UsageError(f'{flag}: {path} is a directory')
        if os.path.lexists(path):
            try:  # opened for appending and closed: the file is left as it is
                open(path, 'a').close()
            except OSError as exc:
                raise UsageError(f'{flag}: {path}: cannot write ({exc.strerror})') from None
        _writable_dir(flag, path, os.path.dirname(os.path.abspath(path)))


def add_scheduling_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--rt-priority``, ``--cpu`` and ``--lock-memory``: both nodes of every rig."""
    group = parser.add_argument_group(
        'real-time scheduling of the rig nodes (real time only; docs/nodes.md)')
    group.add_argument('--rt-priority', type=setting(cfg.SchedulingParams, 'realtime_priority'),
                       default=0, metavar='P',
                       help='SCHED_FIFO priority 1-99 of both nodes (their realtime_priority; '
                       'default 0: normal scheduling)')
    group.add_argument('--cpu', type=setting(cfg.SchedulingParams, 'cpu_affinity'), default='',
                       metavar='LIST',
                       help="cores of both nodes, a CPU list such as '1' or '0-1' (their "
                       "cpu_affinity; default: any)")
    group.add_argument('--lock-memory', action='store_true',
                       help='lock the nodes\' memory (their lock_memory)')


def scheduling_overrides(args: argparse.Namespace, real_time: bool) -> dict[str, object]:
    """
    Return the scheduling parameters the flags set (only those given), for every rig node.

    Raises
    ------
    UsageError
        For ``--rt-priority`` without real time.

    """
    if args.rt_priority and not real_time:
        raise UsageError(f'--rt-priority {args.rt_priority}: real time only (add --realtime); '
                         'a lockstep loop at SCHED_FIFO would take the cores from everything '
                         'else')
    values = {'realtime_priority': args.rt_priority, 'cpu_affinity': args.cpu,
              'lock_memory': args.lock_memory}
    defaults = cfg.SchedulingParams()
    return {k: v for k, v in values.items() if v != getattr(defaults, k)}
