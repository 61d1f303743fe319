# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
Imports run only downward: core <- outputs <- ros <- nodes/hil <- commands <- cli, and no circle.

Every import of every module of the package is read with :mod:`ast`, those inside functions
too (a lazy import upward is still an import upward), relative ones resolved.
"""

import ast
import pathlib

import pytest

PACKAGE = pathlib.Path(__file__).resolve().parents[1] / 'dcmotor_ros'

#: The rooms of the package, lowest first, and what each may import of dcmotor_ros.
ALLOWED = {
    # The processes' BLAS threads: set up by the entry points (cli, the tuner node).
    'blas': {'blas'},
    'core': {'core'},
    'outputs': {'core', 'outputs'},
    'ros': {'core', 'ros'},
    'hil': {'core', 'outputs', 'ros', 'hil'},
    'nodes': {'blas', 'core', 'outputs', 'ros', 'hil', 'nodes'},
    'commands': {'blas', 'core', 'outputs', 'ros', 'hil', 'nodes', 'commands'},
    'cli': {'blas', 'core', 'outputs', 'ros', 'hil', 'nodes', 'commands', 'cli'},
    # What the tests and benchmarks share: node processes, probes, the tuner's test session.
    'testing': {'core', 'ros', 'hil', 'testing'},
}


def room(module: str) -> str:
    """Return the room of a dotted module name inside dcmotor_ros ('dcmotor_ros.x.y')."""
    parts = module.split('.')
    if len(parts) == 1:
        return 'package'
    if parts[1] in ALLOWED:
        return parts[1]
    if parts[1].endswith('_node'):
        return 'nodes'
    raise AssertionError(f'{module}: in no room of the house (add it to test_layers.ALLOWED)')


def modules() -> list[tuple[str, pathlib.Path]]:
    out = []
    for path in sorted(PACKAGE.rglob('*.py')):
        rel = path.relative_to(PACKAGE.parent).with_suffix('')
        parts = list(rel.parts)
        if parts[-1] == '__init__':
            parts.pop()
        out.append(('.'.join(parts), path))
    return out


def imports(module: str, path: pathlib.Path) -> list[tuple[int, str]]:
    """Return (line, imported module) of every dcmotor_ros import in the file."""
    package = module if path.name == '__init__.py' else module.rsplit('.', 1)[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'), str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split('.')
                base = base[:len(base) - node.level + 1]
                name = '.'.join(base + ([node.module] if node.module else []))
            else:
                name = node.module
            # ``from dcmotor_ros import commands`` imports a module named by the alias.
            targets = [name] if node.module else [f'{name}.{a.name}' for a in node.names]
            if name == 'dcmotor_ros':
                targets = [f'{name}.{a.name}' for a in node.names]
            found += [(node.lineno, t) for t in targets]
    return [(line, name) for line, name in found
            if name == 'dcmotor_ros' or name.startswith('dcmotor_ros.')]


MODULES = modules()


def test_every_room_is_known():
    assert {room(m) for m, _ in MODULES} >= {'core', 'ros', 'hil', 'nodes', 'commands', 'cli'}


@pytest.mark.parametrize('module,path', MODULES, ids=[m for m, _ in MODULES])
def test_imports_only_downward(module, path):
    here = room(module)
    if here == 'package':
        return
    upward = [f'{path.name}:{line}: imports {name} ({room(name)})'
              for line, name in imports(module, path)
              if room(name) not in ALLOWED[here] and room(name) != 'package']
    assert not upward, f'{module} ({here}) imports upward:\n' + '\n'.join(upward)


def test_the_check_sees_lazy_and_relative_imports(tmp_path):
    # The rule must be able to fail: a lazy relative import from core into hil is caught.
    bad = tmp_path / 'bad.py'
    bad.write_text('def f():\n    from ..hil import runner\n    import dcmotor_ros.cli\n')
    found = [name for _, name in imports('dcmotor_ros.core.bad', bad)]
    assert found == ['dcmotor_ros.hil', 'dcmotor_ros.cli']
    assert room(found[0]) not in ALLOWED['core']


def _module_graph() -> dict[str, set[str]]:
    """
    Return module -> the package's modules it imports.

    A name imported from a module is that module; from a package, the submodule of that name
    when there is one.
    """
    known = {m for m, _ in MODULES}
    graph = {}
    for module, path in MODULES:
        targets = set()
        for _, name in imports(module, path):
            while name not in known and '.' in name:
                name = name.rsplit('.', 1)[0]
            if name != module and name != 'dcmotor_ros':
                targets.add(name)
        graph[module] = targets
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Return the strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_circle():
    circles = _cycles(_module_graph())
    assert not circles, 'modules that import each other (lazily too): ' + '; '.join(
        ' <-> '.join(c) for c in circles)


def test_the_circle_check_can_fail():
    assert _cycles({'a': {'b'}, 'b': {'c'}, 'c': {'a'}, 'd': {'a'}}) == [['a', 'b', 'c']]
    assert _cycles({'a': {'b'}, 'b': set()}) == []
