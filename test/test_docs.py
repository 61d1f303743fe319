# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
The README and the manual in docs/ are current, complete and linked.

The generated regions must equal what ``make docs`` writes; then every table row is read back
here with a markdown parser of this module (not the generator's code) and checked against the
schema it documents: name, type, unit, default and rule.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import math
import pathlib
import re

import pytest
import yaml

from dcmotor_ros.core import config
from dcmotor_ros.hil import settings

REPO = pathlib.Path(__file__).resolve().parents[1]
DOCS = REPO / 'docs'


def _tool(name: str):
    """Import a tool of the repository (``tools/<name>.py``: not part of the package)."""
    spec = importlib.util.spec_from_file_location(name, REPO / 'tools' / f'{name}.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


docgen = _tool('docgen')
README = REPO / 'README.md'
PAGES = [README, *sorted(DOCS.glob('*.md'))]
ROS_TYPES = {bool: 'bool', int: 'integer', float: 'double', str: 'string'}
NODE_SCHEMAS = {
    'motor_sim parameters': (config.PlantParams, config.SimNodeParams),
    'pid_controller parameters': (config.ControllerParams, config.ControllerNodeParams),
}


# -- an independent reader of the markdown ---------------------------------------------------

def region(text: str, name: str) -> str:
    """Return the body of the generated region ``name`` of a page."""
    start = f'<!-- generated: {name} (make docs) -->\n'
    assert text.count(start) == 1, f'region {name!r}: expected once, found {text.count(start)}'
    return text.split(start, 1)[1].split('<!-- end generated -->', 1)[0]


def table_rows(text: str) -> list[dict[str, str]]:
    """Parse the first markdown table of ``text`` into dicts keyed by the header."""
    lines = [ln for ln in text.splitlines() if ln.startswith('|')]
    cells = [[c.strip().replace('\\|', '|').replace('\\*', '*')
              for c in re.split(r'(?<!\\)\|', ln.strip()[1:-1])] for ln in lines]
    header, sep, *body = cells
    assert all(set(c) <= set('-: ') for c in sep), sep
    assert all(len(row) == len(header) for row in body), 'a row has a wrong number of cells'
    return [dict(zip(header, row)) for row in body]


def code(cell: str) -> str:
    """Return the text of a cell that is one code span."""
    assert cell.startswith('`') and cell.endswith('`'), f'not a code span: {cell!r}'
    return cell[1:-1]


def parse_rule(cell: str) -> dict:
    """Read a rule cell (``finite > 0``, ``one of `a`, `b```, ``true or false``) back."""
    rule = {'gt': None, 'ge': None, 'lt': None, 'le': None, 'choices': None}
    if cell == 'true or false':
        return dict(rule, kind=bool)
    if cell.startswith('one of '):
        return dict(rule, kind=str, choices=tuple(code(c.strip())
                                                  for c in cell[7:].split(',')))
    if cell == 'any string':
        return dict(rule, kind=str)
    head, _, bounds = cell.partition(' ')
    kind = {'finite': float, 'integer': int}[head]
    for part in filter(None, (b.strip() for b in bounds.split(','))):
        op, value = part.split()
        rule[{'>': 'gt', '>=': 'ge', '<': 'lt', '<=': 'le'}[op]] = float(value)
    return dict(rule, kind=kind)


def read_default(cell: str) -> object:
    """Read a default cell back as YAML (``5e-05``, which YAML 1.1 calls a string, as a float)."""
    text = code(cell)
    value = yaml.safe_load(text)
    if isinstance(value, str) and not text.startswith("'"):
        value = float(text)
    return value


def same_value(shown: object, value: object) -> bool:
    """Compare a default read back from YAML with the schema's (floats to 6 digits)."""
    if isinstance(value, (list, tuple)):
        return isinstance(shown, list) and len(shown) == len(value) and all(
            same_value(s, v) for s, v in zip(shown, value))
    if isinstance(value, bool) or isinstance(value, str):
        return shown == value
    if isinstance(value, float):
        return isinstance(shown, (int, float)) and math.isclose(shown, value, rel_tol=5e-6)
    return shown == value


def check_param_rows(rows: list[dict[str, str]], classes: tuple[type, ...]) -> None:
    """Check each row of a parameter table against the fields of ``classes``, in order."""
    fields = [(f.name, spec) for cls in classes for f, spec in
              zip(dataclasses.fields(cls), config.field_specs(cls).values())]
    assert [code(r['parameter']) for r in rows] == [n for n, _ in fields]
    for row, (name, spec) in zip(rows, fields):
        assert row['type'] == ROS_TYPES[spec['type']], name
        assert row['unit'] == (spec.get('unit') or '-'), name
        default = read_default(row['default'])
        assert same_value(default, spec['default']), (name, row['default'], spec['default'])
        rule = parse_rule(row['rule'])
        assert rule['kind'] is spec['type'], (name, row['rule'])
        for key in ('gt', 'ge', 'lt', 'le'):
            if spec['type'] is not bool and not spec.get('choices'):
                assert rule[key] == spec.get(key), (name, key, row['rule'])
        assert rule['choices'] == (tuple(spec['choices']) if spec.get('choices') else None)
        assert row['description'] == spec.get('doc', ''), name


def slug(heading: str) -> str:
    """Return the anchor GitHub gives a heading."""
    text = re.sub(r'[^\w\- ]', '', heading.strip().lower())
    return text.replace(' ', '-')


def anchors(path: pathlib.Path) -> set[str]:
    """Return every heading anchor of a markdown file (duplicates numbered as GitHub does)."""
    seen: dict[str, int] = {}
    out = set()
    for line in strip_code(path.read_text(encoding='utf-8'), spans=False).splitlines():
        m = re.match(r'#{1,6} (.*)', line)
        if m:
            s = slug(m.group(1))
            out.add(f'{s}-{seen[s]}' if s in seen else s)
            seen[s] = seen.get(s, 0) + 1
    return out


def strip_code(text: str, spans: bool = True) -> str:
    """Drop fenced code blocks (and code spans), where a link or heading is only text."""
    text = re.sub(r'^```.*?^```', '', text, flags=re.S | re.M)
    return re.sub(r'`[^`\n]*`', '', text) if spans else text


# -- the generated text is current -----------------------------------------------------------

@pytest.mark.parametrize('path', sorted(docgen.outputs()), ids=lambda p: p.name)
def test_committed_text_is_what_make_docs_writes(path):
    want = docgen.outputs()[path]
    assert path.read_text(encoding='utf-8') == want, f'{path.name} is stale: run make docs'


def test_each_table_lives_in_one_place():
    text = ''.join(p.read_text(encoding='utf-8') for p in PAGES)
    for name in docgen.regions():
        assert text.count(f'<!-- generated: {name} (make docs) -->') == 1, name


# -- each row against its schema -------------------------------------------------------------

@pytest.mark.parametrize('name', sorted(NODE_SCHEMAS))
def test_node_parameter_rows_match_the_schema(name):
    rows = table_rows(region((DOCS / 'nodes.md').read_text(encoding='utf-8'), name))
    check_param_rows(rows, NODE_SCHEMAS[name])


def test_tuner_parameter_rows_match_the_schema():
    rows = table_rows(region((DOCS / 'ga_tuner.md').read_text(encoding='utf-8'),
                             'ga_tuner parameters'))
    assert [code(r['parameter']) for r in rows] == list(settings.PARAMETERS)
    for row, (name, param) in zip(rows, settings.PARAMETERS.items()):
        default = param.default
        kind = type(default[0]) if isinstance(default, list) else type(default)
        assert row['type'] == ROS_TYPES[kind] + ('[]' if isinstance(default, list) else '')
        assert row['unit'] == (param.unit or '-'), name
        assert same_value(read_default(row['default']), default), name
        assert row['rule'] == param.rule and param.rule, name
        assert row['set'] == ('start-up' if param.read_only else 'idle'), name
        assert row['description'] == param.doc, name


def test_the_generator_renders_every_kind_of_field():
    meta = {'doc': 'd', 'unit': '', 'gt': None, 'ge': None, 'le': None, 'choices': None}

    @dataclasses.dataclass(frozen=True)
    class Fields:
        flag: bool = dataclasses.field(default=True, metadata=meta)
        count: int = dataclasses.field(default=3, metadata=dict(meta, ge=1.0))
        tiny: float = dataclasses.field(default=5e-5, metadata=dict(meta, ge=0.0, lt=1.0))
        ratio: float = dataclasses.field(default=0.25, metadata=dict(meta, unit='1', gt=0.0,
                                                                     le=1.0))
        name: str = dataclasses.field(default='a', metadata=dict(meta, choices=('a', 'b|c')))
        free: str = dataclasses.field(default='', metadata=meta)

    check_param_rows(table_rows(docgen.param_table(Fields)), (Fields,))
    want = {'gt': 0.0, 'ge': None, 'lt': None, 'le': 1.0, 'choices': None, 'kind': float}
    assert parse_rule('finite > 0, <= 1') == want


def test_an_unknown_region_is_refused():
    with pytest.raises(KeyError, match='unknown generated region'):
        docgen.render_page('<!-- generated: nothing (make docs) -->\n<!-- end generated -->')


# -- every command and flag ------------------------------------------------------------------

def cli_sections() -> dict[str, str]:
    text = (DOCS / 'cli.md').read_text(encoding='utf-8')
    parts = re.split(r'^## `dcmotor (\w+)`\n', text, flags=re.M)
    return dict(zip(parts[1::2], parts[2::2]))


@pytest.mark.parametrize('command', sorted(docgen.subcommands()))
def test_every_flag_of_every_command_is_in_cli_md(command):
    sections = cli_sections()
    assert command in sections, f'docs/cli.md has no section for dcmotor {command}'
    rows = table_rows(region(sections[command], f'dcmotor {command} flags'))
    documented = {f.strip() for r in rows for f in r['flag'].replace('`', '').split(',')}
    sub = docgen.subcommands()[command]
    for action in sub._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        if not action.option_strings:  # a positional: named in the section's text
            name = action.metavar or action.dest.upper()
            assert name in sections[command], f'dcmotor {command}: positional {name}'
            continue
        assert set(action.option_strings) <= documented, action.option_strings
        row = next(r for r in rows if f'`{action.option_strings[0]}`' in r['flag'])
        if action.required:
            assert row['default'] == 'required'
        elif action.default not in (None, [], False):
            assert code(row['default']) == str(action.default), action.option_strings


def test_a_new_command_gets_a_section_of_its_own():
    known = {'dcmotor simulate flags': lambda: 'S\n', 'dcmotor calibrate flags': lambda: 'C\n'}
    page = '## `dcmotor simulate`\n\n<!-- generated: dcmotor simulate flags (make docs) -->\n' \
        '<!-- end generated -->\n'
    out = docgen.render_page(docgen.add_missing_commands(page, known), known)
    assert out.count('## `dcmotor calibrate`') == 1 and out.count('## `dcmotor simulate`') == 1
    assert region(out, 'dcmotor calibrate flags') == 'C\n'
    assert docgen.add_missing_commands(out, known) == out


# -- links, length, the opening --------------------------------------------------------------

@pytest.mark.parametrize('page', PAGES, ids=lambda p: p.name)
def test_every_relative_link_resolves(page):
    text = strip_code(page.read_text(encoding='utf-8'))
    targets = re.findall(r'\]\(([^)\s]+)\)', text)
    for target in targets:
        if re.match(r'[a-z]+:', target):
            continue
        file, _, anchor = target.partition('#')
        path = (page.parent / file).resolve() if file else page
        assert path.exists(), f'{page.name}: {target}: no such file'
        if anchor:
            assert path.suffix == '.md' and anchor in anchors(path), \
                f'{page.name}: {target}: no such heading'


def test_the_readme_is_a_landing_page():
    lines = README.read_text(encoding='utf-8').splitlines()
    assert len(lines) <= 200
    long_lines = [i + 1 for i, line in enumerate(lines) if len(line) > 100]
    assert not long_lines, f'README lines over 100 columns: {long_lines}'
    first_block = '\n'.join(lines).split('```\n', 2)[1]
    assert first_block.startswith('make demo') and '\nmake test' in first_block
    assert '\n## ' not in '\n'.join(lines).split('```\n', 1)[0]
    for page in ('nodes', 'ga_tuner', 'cli', 'model', 'reproduce', 'benchmarks'):
        assert f'](docs/{page}.md' in '\n'.join(lines), f'docs/{page}.md is not in the map'


def test_every_page_of_the_manual_is_reachable_from_the_readme():
    seen, todo = set(), [README]
    while todo:
        page = todo.pop()
        for target in re.findall(r'\]\(([^)#\s]+\.md)(?:#[^)]*)?\)', strip_code(page.read_text())):
            path = (page.parent / target).resolve()
            if path not in seen and path.exists():
                seen.add(path)
                todo.append(path)
    missing = [p.name for p in DOCS.glob('*.md') if p.resolve() not in seen]
    assert not missing, f'docs pages no link leads to (add them to the README map): {missing}'


def test_the_readme_python_example_runs_and_prints_what_it_says(capsys):
    blocks = re.findall(r'^```python\n(.*?)^```', README.read_text(encoding='utf-8'),
                        flags=re.M | re.S)
    assert len(blocks) == 1, 'the README has one python example'
    said = re.findall(r'# -> (.*)$', blocks[0], flags=re.M)
    assert said, 'the README example says what it prints (# -> ...)'
    exec(compile(blocks[0], 'README.md', 'exec'), {})
    assert capsys.readouterr().out.splitlines() == said
