"""Lint: flake8 over the sources, mypy over the packages, no rclpy in the ROS-free core modules.

flake8 reads its configuration (99 columns, single quotes through flake8-quotes) from the
repository's ``setup.cfg``, as ``make lint`` does; mypy reads its own from there too (the
``[mypy]`` section: Python 3.11, the files it checks, the untyped third-party modules).
"""

import ast
import json
from pathlib import Path
import subprocess
import sys

import pytest

REPO = Path(__file__).resolve().parents[2]
SRC = REPO / 'ros_ws' / 'src'

#: Directories flake8 checks (each only when it exists), relative to the repository.
LINT_TARGETS = tuple(name for name in ('ros_ws/src', 'tests', 'bench', 'docs', 'examples',
                                       'tools')
                     if (REPO / name).is_dir())

#: Rooms that may reach rclpy: the nodes, the rclpy glue of flexlink_msgs_py, and the command
#: line (which starts graphs through ``nodes/``).
ROS_ROOMS = ('nodes', 'ros', 'cli')

#: Modules shared by nodes, tools, the batch engine and the analysis: every module of the three
#: packages outside :data:`ROS_ROOMS`. They must not import rclpy, not even inside a function,
#: nor load it through what they import.
PACKAGES = ('flexlink_msgs_py', 'flexlink_plant', 'flexlink_impedance_controller')


def _core_modules():
    for package in PACKAGES:
        base = REPO / 'ros_ws' / 'src' / package
        for path in sorted((base / package).rglob('*.py')):
            relative = path.relative_to(base)
            if path.name != '__init__.py' and not set(relative.parts[1:-1]) & set(ROS_ROOMS):
                yield relative.as_posix()


CORE_MODULES = tuple(_core_modules())

FORBIDDEN = 'rclpy'


def module_path(relative):
    """Path of ``<package>/<module>.py`` inside ``ros_ws/src/<package>``."""
    return SRC / relative.split('/', 1)[0] / relative


def forbidden_imports(path, forbidden=FORBIDDEN):
    """Every import of ``forbidden`` in a Python file, at any depth.

    Parameters
    ----------
    path : pathlib.Path
        The source file.
    forbidden : str
        Top-level package name.

    Returns
    -------
    list of str
        ``'<line>: <statement>'`` for every ``import``, ``from ... import`` and
        ``importlib.import_module`` / ``__import__`` call with a literal name.
    """
    tree = ast.parse(path.read_text(), filename=str(path))
    found = []

    def is_forbidden(name):
        return name is not None and name.split('.')[0] == forbidden

    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if is_forbidden(alias.name):
                    found.append(f'{node.lineno}: import {alias.name}')
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0 and is_forbidden(node.module):
                found.append(f'{node.lineno}: from {node.module} import ...')
        elif isinstance(node, ast.Call) and node.args:
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, 'id', None)
            first = node.args[0]
            if (name in ('import_module', '__import__') and isinstance(first, ast.Constant)
                    and isinstance(first.value, str) and is_forbidden(first.value)):
                found.append(f'{node.lineno}: {name}({first.value!r})')
    return found


def test_flake8_is_configured():
    result = subprocess.run([sys.executable, '-m', 'flake8', '--version'],
                            capture_output=True, text=True, cwd=REPO, timeout=120)
    assert result.returncode == 0, result.stderr
    assert 'flake8-quotes' in result.stdout, 'flake8-quotes is not installed'
    config = (REPO / 'setup.cfg').read_text()
    assert '[flake8]' in config and 'max-line-length = 99' in config
    assert 'inline-quotes = single' in config


def test_flake8_excludes_no_source_file():
    """setup.cfg's exclude names outputs only: a bare name there (``runs``) would also hide
    every folder of that name from flake8, such as the controller's ``runs/`` room."""
    import configparser
    import fnmatch

    config = configparser.ConfigParser()
    config.read(REPO / 'setup.cfg')
    patterns = [p.strip() for p in config['flake8']['exclude'].split(',') if p.strip()]
    hidden = sorted(str(path.relative_to(REPO)) for target in LINT_TARGETS
                    for path in (REPO / target).rglob('*.py')
                    if any(fnmatch.fnmatch(part, pattern) for part in path.relative_to(REPO).parts
                           for pattern in patterns if '/' not in pattern))
    assert hidden == []


def test_flake8_finds_nothing():
    result = subprocess.run([sys.executable, '-m', 'flake8', *LINT_TARGETS],
                            capture_output=True, text=True, cwd=REPO, timeout=600)
    findings = result.stdout.strip()
    if result.returncode != 0 or findings:
        pytest.fail(f'flake8 {" ".join(LINT_TARGETS)} found {len(findings.splitlines())} '
                    f'problem(s):\n{findings}\n{result.stderr}', pytrace=False)


#: What mypy checks (the ``files`` of setup.cfg's ``[mypy]`` section): the Python modules of
#: the three packages and the examples.
MYPY_TARGETS = ('ros_ws/src/flexlink_msgs_py/flexlink_msgs_py',
                'ros_ws/src/flexlink_plant/flexlink_plant',
                'ros_ws/src/flexlink_impedance_controller/flexlink_impedance_controller',
                'examples')


def test_mypy_is_configured():
    import configparser

    config = configparser.ConfigParser()
    config.read(REPO / 'setup.cfg')
    assert config['mypy']['python_version'] == '3.11'
    assert tuple(config['mypy']['files'].replace(',', ' ').split()) == MYPY_TARGETS
    assert not any(config[section].getboolean('ignore_errors', False)
                   for section in config.sections() if section.startswith('mypy')), \
        'no module is exempt from mypy'
    for section in STRICT_SECTIONS:
        assert section in config, f'setup.cfg has no [{section}] section (strict mypy)'
        missing = [flag for flag in STRICT_FLAGS if not config[section].getboolean(flag, False)]
        assert not missing, f'[{section}] does not set {", ".join(missing)}'


#: The modules mypy checks strictly (setup.cfg: per-module sections, as ``strict = True`` is a
#: global option only): the message contract package and the controller's design and control
#: rooms.
STRICT_SECTIONS = ('mypy-flexlink_msgs_py.*', 'mypy-flexlink_impedance_controller.design.*',
                   'mypy-flexlink_impedance_controller.control.*')

#: The per-module flags of ``mypy --strict`` each strict section sets.
STRICT_FLAGS = ('disallow_untyped_defs', 'disallow_incomplete_defs', 'disallow_untyped_calls',
                'disallow_untyped_decorators', 'disallow_any_generics',
                'disallow_subclassing_any', 'check_untyped_defs', 'no_implicit_reexport',
                'warn_return_any', 'strict_equality', 'extra_checks')


def test_mypy_finds_nothing(tmp_path):
    # A fresh cache: the result does not depend on an earlier run (about 20 s on 2 cores).
    result = subprocess.run([sys.executable, '-m', 'mypy', '--cache-dir', str(tmp_path),
                             *MYPY_TARGETS], capture_output=True, text=True, cwd=REPO,
                            timeout=600)
    if result.returncode != 0:
        pytest.fail(f'mypy {" ".join(MYPY_TARGETS)} (exit {result.returncode}):\n'
                    f'{result.stdout}{result.stderr}', pytrace=False)


def test_forbidden_import_detector(tmp_path):
    path = tmp_path / 'sample.py'
    path.write_text(
        'import os\n'
        'from . import rclpy_free\n'
        'import rclpyx\n'
        'def f():\n'
        '    from rclpy.qos import QoSProfile\n'
        '    import numpy, rclpy.node\n'
        '    return importlib.import_module("rclpy")\n')
    assert forbidden_imports(path) == ['5: from rclpy.qos import ...', '6: import rclpy.node',
                                       "7: import_module('rclpy')"]


@pytest.mark.parametrize('relative', CORE_MODULES)
def test_core_module_does_not_import_rclpy(relative):
    path = module_path(relative)
    assert path.is_file(), f'{relative}: core module missing'
    found = forbidden_imports(path)
    assert not found, (f'{path.relative_to(REPO)} imports {FORBIDDEN}:\n  '
                       + '\n  '.join(found))


def test_core_modules_do_not_load_rclpy_transitively():
    modules = [relative[:-3].replace('/', '.') for relative in CORE_MODULES]
    code = ('import json, sys\n'
            f'for name in {modules!r}:\n'
            '    __import__(name)\n'
            f'print(json.dumps(sorted(m for m in sys.modules if m.split(".")[0] == '
            f'{FORBIDDEN!r})))\n')
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            cwd=REPO, timeout=120)
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout) == [], 'importing the core modules loads rclpy'


def test_subcommands_follow_one_naming_scheme():
    # Every subcommand module has register(subparsers); every subcommand NAME runs
    # NAME_command(args: argparse.Namespace) -> int of its module (bag: for each action).
    import argparse
    import inspect

    from flexlink_impedance_controller.cli.main import build_parser, SUBCOMMAND_MODULES

    def parsers(action_parser):
        for action in action_parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                yield from action.choices.items()

    found = {}
    for name, parser in parsers(build_parser()):
        leaves = [sub for _, sub in parsers(parser)] or [parser]
        for leaf in leaves:
            func = leaf.get_default('func')
            assert func.__name__ == f'{name}_command', (name, func.__name__)
            assert func.__module__ in SUBCOMMAND_MODULES, (name, func.__module__)
            signature = inspect.signature(func)
            assert [p.annotation for p in signature.parameters.values()] == \
                [argparse.Namespace] and signature.return_annotation is int, name
            found[name] = func.__module__
    assert sorted(found) == ['analyze', 'bag', 'batch', 'compare', 'design', 'modes', 'plot',
                             'run', 'sweep', 'tune', 'watch']
    for module in SUBCOMMAND_MODULES:
        register = sys.modules[module].register
        assert inspect.signature(register).return_annotation is None, module
