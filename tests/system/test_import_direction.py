"""One import direction through the three packages, read from the sources (no import runs).

Every ``import`` and ``from ... import`` of every module, at the top level and inside functions,
is checked against the rooms of docs/architecture.md:

* across packages: ``flexlink_msgs_py`` <- ``flexlink_plant`` <- ``flexlink_impedance_controller``
  (a package imports only the ones to its left);
* inside a package: a module imports from its own room or a lower one (the order of
  :data:`ROOMS`), never a higher one, and never a name of a package's ``__init__``;
* rclpy only under ``nodes/`` (and the rclpy glue of ``flexlink_msgs_py/ros/``); the ``cli``
  room reaches it through ``nodes/`` only.
"""

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[2] / 'ros_ws' / 'src'

#: The packages, lowest first: a package imports only those before it.
PACKAGES = ('flexlink_msgs_py', 'flexlink_plant', 'flexlink_impedance_controller')

#: The rooms of each package, lowest first; '' is the package's top-level modules.
ROOMS = {
    'flexlink_msgs_py': ('', 'bag', 'foxglove', 'ros', 'nodes', 'cli'),
    'flexlink_plant': ('', 'nodes'),
    'flexlink_impedance_controller': ('design', 'control', 'scenario', 'runs', 'analysis',
                                      'nodes', 'experiments', 'cli'),
}

#: Rooms whose modules may import rclpy.
RCLPY_ROOMS = {
    'flexlink_msgs_py': ('ros', 'nodes'),
    'flexlink_plant': ('nodes',),
    'flexlink_impedance_controller': ('nodes',),
}


def _modules():
    """(package, room, dotted name, path) of every module of the three packages."""
    for package in PACKAGES:
        base = SRC / package
        for path in sorted((base / package).rglob('*.py')):
            parts = path.relative_to(base).with_suffix('').parts
            if parts[-1] == '__init__':
                continue
            room = parts[1] if len(parts) > 2 else ''
            yield package, room, '.'.join(parts), path


MODULES = list(_modules())
DOTTED = {dotted for _, _, dotted, _ in MODULES}
SUBPACKAGES = {dotted.rsplit('.', 1)[0] for dotted in DOTTED}


def imported_modules(tree: ast.AST, package: str) -> list:
    """(line, dotted module) of every import in ``tree``; a name imported from a package
    counts as the sub-module of that name when there is one, else as the package itself."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                found.append((node.lineno, f'<relative import level {node.level}>'))
                continue
            module = node.module or ''
            if module in SUBPACKAGES or module in PACKAGES:
                for alias in node.names:
                    candidate = f'{module}.{alias.name}'
                    found.append((node.lineno, candidate if candidate in DOTTED
                                  or candidate in SUBPACKAGES else module))
            else:
                found.append((node.lineno, module))
    return sorted(found)


def _room_of(dotted: str):
    parts = dotted.split('.')
    package = parts[0]
    if package not in ROOMS:
        return None, None
    if len(parts) > 2 and parts[1] in ROOMS[package]:
        return package, parts[1]
    return package, ''


def violations(package: str, room: str, tree: ast.AST) -> list:
    """What breaks the direction in one module's source, one line each."""
    found = []
    for line, target in imported_modules(tree, package):
        if target.startswith('<relative'):
            found.append(f'{line}: {target} (write the absolute module)')
            continue
        top = target.split('.')[0]
        if top == 'rclpy' and room not in RCLPY_ROOMS[package]:
            found.append(f'{line}: rclpy outside {"/".join(RCLPY_ROOMS[package])}')
            continue
        if top not in PACKAGES:
            continue
        if PACKAGES.index(top) > PACKAGES.index(package):
            found.append(f'{line}: {target} (package {top} is above {package})')
            continue
        if top != package:
            continue
        if target in PACKAGES or target in SUBPACKAGES:
            found.append(f'{line}: {target} (a name of a package __init__; import its module)')
            continue
        _, target_room = _room_of(target)
        order = ROOMS[package]
        if target_room not in order:
            found.append(f'{line}: {target} (in no room of {package})')
        elif order.index(target_room) > order.index(room):
            found.append(f'{line}: {target} (room {target_room or "top"} is above '
                         f'{room or "top"})')
    return found


def test_every_module_is_in_a_room():
    loose = [dotted for package, room, dotted, _ in MODULES if room not in ROOMS[package]]
    assert loose == []


@pytest.mark.parametrize('package, room, dotted, path', MODULES,
                         ids=[dotted for _, _, dotted, _ in MODULES])
def test_imports_follow_the_direction(package, room, dotted, path):
    assert violations(package, room, ast.parse(path.read_text())) == []


def test_the_checker_finds_each_kind_of_breach():
    source = ('import rclpy\n'
              'from flexlink_impedance_controller.cli.main import main\n'
              'def f():\n'
              '    from flexlink_impedance_controller.analysis.figures import write_overlay\n'
              '    from flexlink_impedance_controller.design.surface import design_surface\n'
              'from . import x\n'
              'from flexlink_impedance_controller import design\n'
              'from flexlink_impedance_controller.nodes import graph\n')
    found = violations('flexlink_impedance_controller', 'runs', ast.parse(source))
    assert found == ['1: rclpy outside nodes',
                     '2: flexlink_impedance_controller.cli.main (room cli is above runs)',
                     '4: flexlink_impedance_controller.analysis.figures (room analysis is above '
                     'runs)',
                     '6: <relative import level 1> (write the absolute module)',
                     '7: flexlink_impedance_controller.design (a name of a package __init__; '
                     'import its module)',
                     '8: flexlink_impedance_controller.nodes.graph (room nodes is above runs)']
    assert violations('flexlink_msgs_py', 'bag', ast.parse(
        'from flexlink_plant.model import modal_model\n')) == [
        '1: flexlink_plant.model (package flexlink_plant is above flexlink_msgs_py)']
