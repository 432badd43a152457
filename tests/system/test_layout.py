"""The unit tests mirror the packages: every core module has its own test module.

A module ``ros_ws/src/<package>/<package>/<room>/<module>.py`` outside the ``nodes/``, ``ros/``
and ``cli/`` rooms (which need a node, an rclpy context or a command-line process, and are
tested from tests/graph and tests/system) has
``tests/unit/<package>/<room>/test_<module>.py``; the top-level modules of a package have
``tests/unit/<package>/test_<module>.py``.
"""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SRC = ROOT / 'ros_ws' / 'src'
UNIT = ROOT / 'tests' / 'unit'

#: The packages whose modules are mirrored.
PACKAGES = ('flexlink_msgs_py', 'flexlink_plant', 'flexlink_impedance_controller')

#: Rooms whose modules are tested with processes, not mirrored in tests/unit.
PROCESS_ROOMS = frozenset({'nodes', 'ros', 'cli'})


def core_modules():
    """``(package, relative path)`` of every core module, e.g. ``('flexlink_plant',
    PurePath('contact.py'))``, in a stable order."""
    found = []
    for package in PACKAGES:
        top = SRC / package / package
        for path in sorted(top.rglob('*.py')):
            relative = path.relative_to(top)
            if path.name == '__init__.py' or PROCESS_ROOMS & set(relative.parts[:-1]):
                continue
            found.append((package, relative))
    return found


def expected_test(package, relative):
    """The unit test module of a core module."""
    return UNIT / package / relative.parent / f'test_{relative.name}'


def test_the_layout_finds_the_modules_it_is_about():
    # Not vacuous: the rooms are read, the process rooms left out.
    modules = {f'{package}/{relative.as_posix()}' for package, relative in core_modules()}
    assert {'flexlink_plant/plant.py', 'flexlink_msgs_py/bag/io.py',
            'flexlink_impedance_controller/scenario/schedule.py',
            'flexlink_impedance_controller/experiments/workers.py'} <= modules
    assert not any(part in PROCESS_ROOMS for name in modules for part in name.split('/')[1:-1])
    assert expected_test('flexlink_impedance_controller', Path('runs') / 'data.py') == (
        UNIT / 'flexlink_impedance_controller' / 'runs' / 'test_data.py')


def test_every_core_module_has_its_unit_test_module():
    missing = [f'{expected_test(package, relative).relative_to(ROOT).as_posix()} (for '
               f'{package}/{relative.as_posix()})'
               for package, relative in core_modules()
               if not expected_test(package, relative).is_file()]
    assert not missing, (f'{len(missing)} core modules have no unit test module of their own '
                         '(tests/unit mirrors the packages):\n  ' + '\n  '.join(missing))
