# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Write the generated parts of the manual from their single sources (``make docs``).

The parameter tables of the three nodes come from their schemas (:mod:`dcmotor_ros.core.config`,
:mod:`dcmotor_ros.hil.settings`), the flag tables of ``docs/cli.md`` from the ``dcmotor``
argument parser, and ``config/ga_tuner.yaml`` from :func:`dcmotor_ros.hil.settings.params_yaml`.
A generated region sits between ``<!-- generated: NAME (make docs) -->`` and
``<!-- end generated -->``; everything outside the markers is left as written.
``python tools/docgen.py`` rewrites every region and file; ``--check`` only says which differ
(exit code 1).  A tool of the repository, not of the package: it reads the parser of
:mod:`dcmotor_ros.cli` and the schemas, and is not installed.
"""

from __future__ import annotations

import argparse
import pathlib
import re
import sys
from typing import Any, Callable

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))  # the checkout's package

from dcmotor_ros.cli import build_parser  # noqa: E402
from dcmotor_ros.core import config  # noqa: E402
from dcmotor_ros.hil import settings  # noqa: E402

__all__ = ['REPO', 'REGION', 'format_value', 'param_table', 'tuner_table', 'flag_table',
           'subcommands', 'regions', 'render_page', 'add_missing_commands', 'outputs',
           'main']

REPO = pathlib.Path(__file__).resolve().parents[1]

#: A generated region: its name and its body (the text between the markers).
REGION = re.compile(r'<!-- generated: (?P<name>[^>]+?) \(make docs\) -->\n'
                    r'(?P<body>.*?)<!-- end generated -->', re.S)

_ROS_TYPES = {bool: 'bool', int: 'integer', float: 'double', str: 'string'}
_BOUNDS = (('gt', '>'), ('ge', '>='), ('lt', '<'), ('le', '<='))


def format_value(value: Any) -> str:
    """Spell a default as a ROS 2 parameter file would (floats to 6 significant digits)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return f'{value:.6g}'
    if isinstance(value, str):
        return f"'{value}'"
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(format_value(v) for v in value) + ']'
    return str(value)


def _type_name(value: Any) -> str:
    if isinstance(value, (list, tuple)):
        inner = {_ROS_TYPES.get(type(v), type(v).__name__) for v in value}
        return (inner.pop() if len(inner) == 1 else 'any') + '[]'
    return _ROS_TYPES.get(type(value), type(value).__name__)


def _cell(text: str) -> str:
    return str(text).replace('|', '\\|').replace('*', '\\*').replace('\n', ' ')


def _rule(spec: dict[str, Any]) -> str:
    """Say a field's rule in a table cell: ``finite > 0``, ``one of `a`, `b```, ``integer``."""
    kind = spec['type']
    if kind is bool:
        return 'true or false'
    if spec.get('choices'):
        return 'one of ' + ', '.join(f'`{c}`' for c in spec['choices'])
    if kind is str:
        return 'any string'
    bounds = [f'{op} {spec[key]:g}' for key, op in _BOUNDS if spec.get(key) is not None]
    head = 'integer' if kind is int else 'finite'
    return ' '.join([head, ', '.join(bounds)]).strip()


def _table(header: tuple[str, ...], rows: list[tuple[str, ...]]) -> str:
    lines = ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    lines += ['| ' + ' | '.join(_cell(c) for c in row) + ' |' for row in rows]
    return '\n'.join(lines) + '\n'


def param_table(*classes: type) -> str:
    """
    Tabulate the fields of parameter dataclasses of :mod:`dcmotor_ros.core.config`.

    Parameters
    ----------
    *classes : type
        Dataclasses whose fields carry ``doc``, ``unit``, ``gt``/``ge``/``le`` and
        ``choices`` metadata (:func:`dcmotor_ros.core.config.field_specs`).

    Returns
    -------
    str
        A markdown table: parameter, type, unit, default, rule, description.

    """
    rows = []
    for cls in classes:
        for name, spec in config.field_specs(cls).items():
            rows.append((f'`{name}`', _ROS_TYPES.get(spec['type'], spec['type'].__name__),
                         spec.get('unit') or '-', f'`{format_value(spec["default"])}`',
                         _rule(spec), spec.get('doc', '')))
    return _table(('parameter', 'type', 'unit', 'default', 'rule', 'description'), rows)


def tuner_table() -> str:
    """
    Tabulate :data:`dcmotor_ros.hil.settings.PARAMETERS`.

    Columns: parameter, type, unit, default, rule, when it can be set (``start-up``: read-only;
    ``idle``: also while no run is in flight), description.
    """
    rows = [(f'`{name}`', _type_name(p.default), p.unit or '-', f'`{format_value(p.default)}`',
             p.rule, 'start-up' if p.read_only else 'idle', p.doc)
            for name, p in settings.PARAMETERS.items()]
    return _table(('parameter', 'type', 'unit', 'default', 'rule', 'set', 'description'), rows)


def subcommands(parser: argparse.ArgumentParser | None = None) -> dict[str, Any]:
    """Return ``name -> subparser`` of the ``dcmotor`` command, in the parser's order."""
    parser = parser or build_parser()
    # Private: argparse (Python 3.11) lists a parser's actions only in ``_actions``.
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


_DEFAULT_IN_HELP = (
    re.compile(r'\s*\((?P<keep>[^()]*?);\s*default: (?P<default>[^()]*)\)$'),
    re.compile(r'\s*\(default: (?P<default>[^()]*(?:\([^()]*\)[^()]*)*)\)$'),
    re.compile(r'[;,]\s*default: (?P<default>[^()]*)$'),
)


def _split_help(text: str) -> tuple[str, str]:
    """Split a flag's help into its meaning and the default it states, if any."""
    for pattern in _DEFAULT_IN_HELP:
        m = pattern.search(text)
        if m:
            keep = m.groupdict().get('keep')
            meaning = text[:m.start()] + (f' ({keep})' if keep else '')
            return meaning, m.group('default')
    return text, ''


def _flag_row(action: argparse.Action) -> tuple[str, ...]:
    flags = ', '.join(f'`{o}`' for o in action.option_strings)
    if action.choices:
        value = ' | '.join(f'`{c}`' for c in action.choices)
    elif isinstance(action.metavar, tuple):
        value = ' '.join(action.metavar)
    elif action.nargs == 0:
        value = ''
    else:
        value = action.metavar or action.dest.upper()
    help_text = (action.help or '') % {**vars(action), 'prog': ''}
    meaning, stated = _split_help(help_text)
    default = action.default
    if action.required:
        shown = 'required'
    elif default is None or default is False or default == [] or default == argparse.SUPPRESS:
        shown = stated
    else:
        shown = f'`{default}`'
    if isinstance(action, argparse._AppendAction) and 'repeat' not in meaning:
        meaning += ' (repeatable)'
    return flags, value, shown, meaning


def flag_table(parser: argparse.ArgumentParser) -> str:
    """Tabulate the flags of one subcommand's parser (every option but ``--help``)."""
    # Private, as in subcommands(): argparse has no public list of a parser's actions.
    rows = [_flag_row(a) for a in parser._actions
            if a.option_strings and not isinstance(a, argparse._HelpAction)]
    return _table(('flag', 'value', 'default', 'meaning'), rows)


def _flags_region(name: str, sub: argparse.ArgumentParser) -> Callable[[], str]:
    return lambda: f'{sub.description}\n\n' + flag_table(sub)


def regions() -> dict[str, Callable[[], str]]:
    """Return ``region name -> function writing its body``."""
    out: dict[str, Callable[[], str]] = {
        'motor_sim parameters': lambda: param_table(config.PlantParams, config.SimNodeParams),
        'pid_controller parameters': lambda: param_table(config.ControllerParams,
                                                         config.ControllerNodeParams),
        'ga_tuner parameters': tuner_table,
    }
    for name, sub in subcommands().items():
        out[f'dcmotor {name} flags'] = _flags_region(name, sub)
    return out


def render_page(text: str, known: dict[str, Callable[[], str]] | None = None) -> str:
    """
    Rewrite every generated region of one page.

    Raises
    ------
    KeyError
        When a region names nothing this module generates.

    """
    known = known if known is not None else regions()

    def body(m: re.Match) -> str:
        name = m.group('name')
        if name not in known:
            raise KeyError(f'unknown generated region {name!r} (known: {", ".join(known)})')
        return (f'<!-- generated: {name} (make docs) -->\n{known[name]()}'
                '<!-- end generated -->')

    return REGION.sub(body, text)


def add_missing_commands(text: str, known: dict[str, Callable[[], str]]) -> str:
    """Append a section to the text of docs/cli.md for each subcommand that has none yet."""
    present = {m.group('name') for m in REGION.finditer(text)}
    for name in known:
        if name.startswith('dcmotor ') and name not in present:
            command = name[:-len(' flags')]
            text = text.rstrip('\n') + (f'\n\n## `{command}`\n\n<!-- generated: {name} '
                                        '(make docs) -->\n<!-- end generated -->\n')
    return text


def outputs(repo: pathlib.Path = REPO) -> dict[pathlib.Path, str]:
    """Return ``path -> the text make docs writes there`` for every generated file."""
    known = regions()
    out = {}
    for path in sorted([repo / 'README.md', *(repo / 'docs').glob('*.md')]):
        text = path.read_text(encoding='utf-8')
        if path.name == 'cli.md':
            text = add_missing_commands(text, known)
        out[path] = render_page(text, known)
    out[repo / 'config' / 'ga_tuner.yaml'] = settings.params_yaml()
    return out


def main(argv: list[str] | None = None) -> int:
    """Write (or with ``--check`` compare) every generated file; return the exit code."""
    parser = argparse.ArgumentParser(prog='python tools/docgen.py',
                                     description=__doc__.strip().splitlines()[0])
    parser.add_argument('--check', action='store_true',
                        help='write nothing; exit 1 when a file differs from what it generates')
    args = parser.parse_args(argv)
    if not (REPO / 'docs').is_dir():
        print(f'{parser.prog}: error: {REPO} is not a source checkout (no docs/)',
              file=sys.stderr)
        return 2
    stale = []
    for path, text in outputs().items():
        old = path.read_text(encoding='utf-8') if path.exists() else None
        if old == text:
            continue
        stale.append(path.relative_to(REPO))
        if not args.check:
            path.write_text(text, encoding='utf-8')
    for path in stale:
        print(f'{"differs" if args.check else "wrote"}: {path}')
    return 1 if args.check and stale else 0


if __name__ == '__main__':
    sys.exit(main())
