# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The ``dcmotor`` command: simulate, tune, reproduce the paper, run the HIL system.

Each subcommand lives in :mod:`dcmotor_ros.commands`.  Exit codes (docs/cli.md): 0 done; 1 the
work failed (any other :class:`DcMotorError`, or an ``OSError`` while it wrote), the reason in
one line; 2 bad input, refused in one line before anything starts (a :class:`UsageError`, a
:class:`ConfigError`, a :class:`CheckpointError`, or a core ``ValueError`` of a setting);
130 Ctrl-C (the HIL commands: 128 + SIGINT, SIGTERM, SIGHUP).
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from dcmotor_ros import commands
from dcmotor_ros.blas import limit_blas_threads
from dcmotor_ros.commands._args import UsageError
from dcmotor_ros.core.errors import CheckpointError, ConfigError, DcMotorError, Interrupted

__all__ = ['main', 'build_parser']


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line and exit code 2."""

    def error(self, message: str) -> None:  # noqa: D102 - argparse hook
        self.exit(2, f'{self.prog}: error: {message}\n')


def build_parser() -> argparse.ArgumentParser:
    """Build the parser of ``dcmotor`` with one subparser per command module."""
    parser = _Parser(prog='dcmotor', description=__doc__.strip().splitlines()[0])
    sub = parser.add_subparsers(dest='command', required=True, metavar='COMMAND',
                                parser_class=_Parser)
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith('_'):
            continue
        module = importlib.import_module(f'{commands.__name__}.{info.name}')
        p = sub.add_parser(info.name, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``dcmotor``; return the exit code."""
    limit_blas_threads()
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except (UsageError, ConfigError, CheckpointError) as exc:
        print(f'dcmotor {args.command}: error: {exc}', file=sys.stderr)
        return 2
    except (KeyboardInterrupt, Interrupted):
        print(f'dcmotor {args.command}: interrupted', file=sys.stderr)
        return 130
    except DcMotorError as exc:  # before ValueError: an IdentificationError is a failed fit
        print(f'dcmotor {args.command}: error: {exc}', file=sys.stderr)
        return 1
    except ValueError as exc:  # the core's rule of a setting, before the work starts
        print(f'dcmotor {args.command}: error: {exc}', file=sys.stderr)
        return 2
    except OSError as exc:  # a write that failed although its place was checked first
        print(f'dcmotor {args.command}: error: {exc}', file=sys.stderr)
        return 1


if __name__ == '__main__':
    sys.exit(main())
