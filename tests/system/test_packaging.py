"""Packaging: ``colcon build`` of ``ros_ws/src`` and what ``ros2 run`` would find in the result.

One build per test session, into pytest's temporary directory (build, install and log bases
all live there; nothing is written into the repository). The executable resolution repeats
what ``ros2 run <pkg> <exe>`` does: ``ament_index_python.get_package_prefix(pkg)`` over
``AMENT_PREFIX_PATH``, then the executable file named ``<exe>`` under ``<prefix>/lib/<pkg>``.
"""

import ast
import configparser
import json
import os
from pathlib import Path
import re
import shutil
import subprocess
import sys
import time
import xml.etree.ElementTree as ElementTree

import pytest
import yaml

REPO = Path(__file__).resolve().parents[2]
SRC = REPO / 'ros_ws' / 'src'

#: The packages of the workspace.
PACKAGES = ('flexlink_msgs_py', 'flexlink_plant', 'flexlink_impedance_controller')

#: Environment variables of a sourced workspace that must not leak into the build.
WORKSPACE_VARIABLES = ('AMENT_PREFIX_PATH', 'COLCON_PREFIX_PATH', 'CMAKE_PREFIX_PATH',
                       'PYTHONPATH')

EMAIL = re.compile(r'^[A-Za-z0-9._%+-]+@[A-Za-z0-9-]+(\.[A-Za-z0-9-]+)*\.[A-Za-z]{2,}$')

# What ros2run's get_executable_path does, over the ament index of AMENT_PREFIX_PATH.
RESOLVE_SCRIPT = '''
import json, os, sys
from ament_index_python.packages import get_package_prefix

def executable_paths(package_name):
    base_path = os.path.join(get_package_prefix(package_name), 'lib', package_name)
    paths = []
    for dirpath, dirnames, filenames in os.walk(base_path):
        dirnames[:] = sorted(d for d in dirnames if d[0] != '.')
        for filename in sorted(filenames):
            path = os.path.join(dirpath, filename)
            if os.access(path, os.X_OK):
                paths.append(path)
    return paths

result = {}
for package_name, executables in json.loads(sys.argv[1]).items():
    paths = executable_paths(package_name)
    result[package_name] = {
        'prefix': get_package_prefix(package_name),
        'executables': {name: [p for p in paths if os.path.basename(p) == name]
                        for name in executables},
    }
print(json.dumps(result))
'''


def clean_environment():
    """The test's environment without the variables of a sourced workspace."""
    env = dict(os.environ)
    for name in WORKSPACE_VARIABLES:
        env.pop(name, None)
    return env


def colcon_command():
    """The colcon of the environment running the tests."""
    exe = Path(sys.executable).parent / 'colcon'
    return [str(exe)] if exe.exists() else [sys.executable, '-m', 'colcon']


def setup_kwargs(package):
    """The literal keyword arguments of the ``setup()`` call in a package's setup.py.

    Module-level string constants (``package_name = ...``) are substituted; arguments that
    are not literals (``find_packages()``, ``glob()``) are left out.
    """
    tree = ast.parse((SRC / package / 'setup.py').read_text())
    constants = {}
    for node in tree.body:
        if (isinstance(node, ast.Assign) and len(node.targets) == 1
                and isinstance(node.targets[0], ast.Name)
                and isinstance(node.value, ast.Constant)):
            constants[node.targets[0].id] = node.value.value
    calls = [node for node in ast.walk(tree) if isinstance(node, ast.Call)
             and getattr(node.func, 'id', None) == 'setup']
    assert len(calls) == 1, f'{package}/setup.py: expected one setup() call'
    kwargs = {}
    for keyword in calls[0].keywords:
        value = keyword.value
        if isinstance(value, ast.Name) and value.id in constants:
            kwargs[keyword.arg] = constants[value.id]
            continue
        try:
            kwargs[keyword.arg] = ast.literal_eval(value)
        except ValueError:
            pass
    return kwargs


def declared_console_scripts(package):
    """Console-script names declared in the package's setup.py."""
    scripts = setup_kwargs(package).get('entry_points', {}).get('console_scripts', [])
    return sorted(entry.split('=', 1)[0].strip() for entry in scripts)


def site_packages(prefix):
    """The single ``lib/python3.X/site-packages`` directory of an install prefix."""
    found = sorted(prefix.glob('lib/python3*/site-packages'))
    assert len(found) == 1, f'{prefix}: expected one site-packages directory, found {found}'
    return found[0]


def installed_console_scripts(prefix, package):
    """Console-script names of the egg-info the build installed under ``prefix``."""
    infos = sorted(site_packages(prefix).glob(f'{package}-*.egg-info'))
    assert len(infos) == 1, f'{package}: expected one installed egg-info, found {infos}'
    parser = configparser.ConfigParser(delimiters=('=',))
    parser.optionxform = str
    parser.read(infos[0] / 'entry_points.txt')
    if not parser.has_section('console_scripts'):
        return []
    return sorted(parser['console_scripts'])


@pytest.fixture(scope='module')
def colcon_build(tmp_path_factory):
    """Run ``colcon build`` once into a temporary directory.

    Returns
    -------
    dict
        ``result`` (CompletedProcess), ``install`` and ``log`` (paths) and ``seconds``.
    """
    base = tmp_path_factory.mktemp('colcon')
    created_before = {path: path.exists() for path in (
        REPO / 'build', REPO / 'install', REPO / 'log',
        REPO / 'ros_ws' / 'build', REPO / 'ros_ws' / 'install', REPO / 'ros_ws' / 'log')}
    command = colcon_command() + [
        '--log-base', str(base / 'log'), 'build',
        '--base-paths', str(SRC),
        '--build-base', str(base / 'build'),
        '--install-base', str(base / 'install'),
    ]
    start = time.monotonic()
    result = subprocess.run(command, cwd=base, env=clean_environment(), capture_output=True,
                            text=True, timeout=600)
    seconds = time.monotonic() - start
    print(f'colcon build took {seconds:.1f} s')
    for path, existed in created_before.items():
        assert path.exists() == existed, f'colcon build wrote {path} into the repository'
    return {'result': result, 'install': base / 'install', 'log': base / 'log',
            'seconds': seconds}


@pytest.fixture(scope='module')
def install(colcon_build):
    """The install base of a successful build."""
    result = colcon_build['result']
    assert result.returncode == 0, (f'colcon build failed ({result.returncode}):\n'
                                    f'{result.stdout[-4000:]}\n{result.stderr[-4000:]}')
    return colcon_build['install']


@pytest.fixture(scope='module')
def workspace_env(install):
    """The environment ``install/setup.sh`` gives, computed from the ament index markers.

    AMENT_PREFIX_PATH holds every install prefix that contains
    ``share/ament_index/resource_index/packages/<pkg>``; PYTHONPATH their site-packages.
    Variables of a workspace sourced in the test's own environment are dropped, as in a
    fresh shell that sources only this install.
    """
    prefixes = [prefix for prefix in sorted(install.iterdir())
                if (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages'
                    / prefix.name).is_file()]
    assert [p.name for p in prefixes] == sorted(PACKAGES)
    env = clean_environment()
    env['AMENT_PREFIX_PATH'] = os.pathsep.join(str(p) for p in prefixes)
    env['PYTHONPATH'] = os.pathsep.join(str(site_packages(p)) for p in prefixes)
    return env


@pytest.fixture(scope='module')
def resolved(install, workspace_env):
    """Result of the ros2run-style resolution of every declared executable."""
    wanted = {package: declared_console_scripts(package) for package in PACKAGES}
    result = subprocess.run([sys.executable, '-c', RESOLVE_SCRIPT, json.dumps(wanted)],
                            env=workspace_env, cwd=install, capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


def test_workspace_holds_the_packages():
    found = sorted(path.parent.name for path in SRC.glob('*/package.xml'))
    assert found == sorted(PACKAGES)


def test_colcon_build_succeeds(colcon_build, install):
    for package in PACKAGES:
        assert (install / package).is_dir(), f'{package} not installed'
        assert f'Finished <<< {package}' in colcon_build['result'].stdout
    assert (install / 'local_setup.sh').is_file() and (install / 'setup.sh').is_file()


def test_colcon_identifies_ament_python_packages(colcon_build, install):
    # colcon-core has no `colcon list` verb (that is colcon-package-information); the build
    # log records the type every package was identified as.
    log = (colcon_build['log'] / 'latest_build' / 'logger_all.log').read_text()
    identified = dict((name, kind) for kind, name in re.findall(
        r"Package '[^']*' with type '([^']+)' and name '([^']+)'", log))
    assert identified == {package: 'ros.ament_python' for package in PACKAGES}


@pytest.mark.parametrize('package', PACKAGES)
def test_package_xml(package):
    root = ElementTree.parse(SRC / package / 'package.xml').getroot()
    assert root.tag == 'package'
    assert root.get('format') == '3'
    assert root.findtext('name') == package
    maintainers = root.findall('maintainer')
    assert maintainers, 'no maintainer'
    for maintainer in maintainers:
        assert EMAIL.match(maintainer.get('email', '')), maintainer.get('email')
        assert maintainer.text and maintainer.text.strip()
    assert root.findtext('export/build_type') == 'ament_python'
    assert root.findtext('license')
    kwargs = setup_kwargs(package)
    assert kwargs.get('name') == package
    assert kwargs.get('version') == root.findtext('version')
    assert kwargs.get('maintainer_email') == maintainers[0].get('email')


@pytest.mark.parametrize('package', PACKAGES)
def test_setup_cfg_installs_scripts_into_lib_package(package):
    parser = configparser.ConfigParser()
    parser.read(SRC / package / 'setup.cfg')
    assert parser.get('develop', 'script_dir') == f'$base/lib/{package}'
    assert parser.get('install', 'install_scripts') == f'$base/lib/{package}'


@pytest.mark.parametrize('package', PACKAGES)
def test_installed_files(install, package):
    prefix = install / package
    marker = prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / package
    assert marker.is_file(), 'ament resource marker not installed'
    assert (SRC / package / 'resource' / package).is_file()
    assert (prefix / 'share' / package / 'package.xml').read_bytes() == (
        SRC / package / 'package.xml').read_bytes()
    assert (site_packages(prefix) / package / '__init__.py').is_file()
    assert installed_console_scripts(prefix, package) == declared_console_scripts(package)


def test_plant_config_installed(install):
    source = SRC / 'flexlink_plant' / 'config' / 'flexlink.yaml'
    installed = (install / 'flexlink_plant' / 'share' / 'flexlink_plant' / 'config'
                 / 'flexlink.yaml')
    assert installed.is_file()
    assert installed.read_bytes() == source.read_bytes()
    document = yaml.safe_load(installed.read_text())
    assert 'ros__parameters' in document['/**']
    # node sections that apply in any namespace (a plain name matches the root one only)
    assert 'ros__parameters' in document['/**/flexlink_plant']
    assert 'ros__parameters' in document['/**/impedance_controller']


@pytest.mark.parametrize('package', PACKAGES)
def test_ament_index_resolves_every_executable(install, resolved, package):
    declared = declared_console_scripts(package)
    assert declared, f'{package} declares no console scripts'
    assert Path(resolved[package]['prefix']) == install / package
    for exe in declared:
        expected = install / package / 'lib' / package / exe
        matches = resolved[package]['executables'][exe]
        assert [Path(p) for p in matches] == [expected], (
            f'ros2 run {package} {exe} would run {matches}, expected {expected}')
        assert os.access(expected, os.X_OK)


def test_local_setup_sh_agrees(install, workspace_env):
    shell = shutil.which('sh')
    if shell is None:
        pytest.skip('no POSIX shell')
    script = ('. "$1/local_setup.sh" && printf "%s\\n%s\\n" "$AMENT_PREFIX_PATH" '
              '"$PYTHONPATH"')
    result = subprocess.run([shell, '-c', script, 'sh', str(install)], env=clean_environment(),
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    ament_prefix_path, python_path = result.stdout.splitlines()[-2:]
    assert set(ament_prefix_path.split(os.pathsep)) == set(
        workspace_env['AMENT_PREFIX_PATH'].split(os.pathsep))
    assert set(python_path.split(os.pathsep)) == set(
        workspace_env['PYTHONPATH'].split(os.pathsep))


def test_installed_flexlink_runs(install, workspace_env, tmp_path):
    package = 'flexlink_impedance_controller'
    exe = install / package / 'lib' / package / 'flexlink'
    result = subprocess.run([str(exe), '--help'], env=workspace_env, cwd=tmp_path,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert 'modes' in result.stdout and 'design' in result.stdout
    result = subprocess.run([str(exe), 'modes', '--json'], env=workspace_env, cwd=tmp_path,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert round(report['modes'][0]['lambda'], 5) == 1.10025


def test_installed_modules_come_from_the_install(install, workspace_env, tmp_path):
    code = ('import json, flexlink_plant.cli_modes, flexlink_msgs_py, '
            'flexlink_impedance_controller.cli.main\n'
            'print(json.dumps([flexlink_plant.cli_modes.__file__, flexlink_msgs_py.__file__, '
            'flexlink_impedance_controller.cli.main.__file__]))\n')
    result = subprocess.run([sys.executable, '-c', code], env=workspace_env, cwd=tmp_path,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    for path in json.loads(result.stdout):
        assert Path(path).resolve().is_relative_to(install.resolve()), path


# --- launch files: what can be checked without launch / launch_ros (not on PyPI) ---------------

LAUNCH_PACKAGE = 'flexlink_impedance_controller'
LAUNCH_FILES = sorted((SRC / LAUNCH_PACKAGE / 'launch').glob('*.launch.py'))


def _calls(tree, name):
    """Every call of ``name(...)`` (a plain name) in an AST."""
    return [node for node in ast.walk(tree) if isinstance(node, ast.Call)
            and getattr(node.func, 'id', None) == name]


def _keyword(call, name):
    found = [k.value for k in call.keywords if k.arg == name]
    return found[0] if found else None


def _argument_values(trees):
    """Launch argument name -> every literal value the launch files give it.

    Defaults of ``DeclareLaunchArgument`` and literal ``('name', 'value')`` pairs (the
    ``launch_arguments`` of an include).
    """
    values = {}
    for tree in trees:
        for call in _calls(tree, 'DeclareLaunchArgument'):
            default = _keyword(call, 'default_value')
            if isinstance(default, ast.Constant):
                values.setdefault(call.args[0].value, set()).add(default.value)
        for node in ast.walk(tree):
            if (isinstance(node, ast.Tuple) and len(node.elts) == 2
                    and all(isinstance(e, ast.Constant) and isinstance(e.value, str)
                            for e in node.elts)):
                values.setdefault(node.elts[0].value, set()).add(node.elts[1].value)
    return values


def _installed_paths(install, call, values):
    """The install-tree paths a ``PathJoinSubstitution([...])`` call stands for."""
    paths = ['']
    for element in call.args[0].elts:
        if isinstance(element, ast.Constant):
            parts = [element.value]
        elif getattr(element.func, 'id', None) == 'FindPackageShare':
            package = element.args[0].value
            parts = [str(install / package / 'share' / package)]
        elif getattr(element.func, 'id', None) == 'LaunchConfiguration':
            parts = sorted(values[element.args[0].value])
        else:
            raise AssertionError(f'unexpected element {ast.dump(element)}')
        paths = [os.path.join(p, part) for p in paths for part in parts]
    return paths


def test_launch_files_exist():
    assert {p.name for p in LAUNCH_FILES} >= {'case_a.launch.py', 'scenario.launch.py'}


@pytest.mark.parametrize('path', LAUNCH_FILES, ids=lambda p: p.name)
def test_launch_file_structure(path):
    tree = ast.parse(path.read_text(), filename=str(path))
    functions = [n.name for n in tree.body if isinstance(n, ast.FunctionDef)]
    assert 'generate_launch_description' in functions, path.name
    declared = _calls(tree, 'DeclareLaunchArgument')
    assert declared, f'{path.name}: declares no launch argument'
    for call in declared:
        assert _keyword(call, 'default_value') is not None, (
            f'{path.name}: launch argument {call.args[0].value} has no default')
    names = {call.args[0].value for call in declared}
    if path.name == 'scenario.launch.py':
        assert names >= {'scenario', 'storage', 'namespace', 'use_sim_time'}
        defaults = {c.args[0].value: getattr(_keyword(c, 'default_value'), 'value', None)
                    for c in declared}
        assert defaults['use_sim_time'] == 'false' and defaults['storage'] == 'mcap'
    # every launch configuration used is declared here or passed to an include
    used = {c.args[0].value for c in _calls(tree, 'LaunchConfiguration')}
    assert used <= names | set(_argument_values([tree])), (path.name, used - names)


def test_launch_files_installed(install):
    share = install / LAUNCH_PACKAGE / 'share' / LAUNCH_PACKAGE
    for path in LAUNCH_FILES:
        assert (share / 'launch' / path.name).read_bytes() == path.read_bytes(), path.name
    scenarios = sorted((REPO / 'scenarios').glob('*.yaml'))
    assert scenarios
    for path in scenarios:
        assert (share / 'scenarios' / path.name).read_bytes() == path.read_bytes(), path.name


def test_launch_files_name_only_installed_things(install, resolved):
    """Every package, executable, parameter file and scenario a launch file names exists."""
    trees = [ast.parse(p.read_text()) for p in LAUNCH_FILES]
    values = _argument_values(trees)
    checked = 0
    for path, tree in zip(LAUNCH_FILES, trees):
        for call in _calls(tree, 'Node'):
            package = _keyword(call, 'package').value
            executable = _keyword(call, 'executable').value
            assert resolved[package]['executables'][executable], (path.name, executable)
            checked += 1
        for call in _calls(tree, 'PathJoinSubstitution'):
            for installed in _installed_paths(install, call, values):
                assert Path(installed).is_file(), (path.name, installed)
                checked += 1
        for call in _calls(tree, 'FindPackageShare'):
            package = call.args[0].value
            assert (install / package / 'share' / package / 'package.xml').is_file()
    # the four nodes, their two parameter sources, the included file
    assert checked >= 7
    assert 'case_a.yaml' in values['scenario']


def test_foxglove_layout_installed(install):
    share = install / LAUNCH_PACKAGE / 'share' / LAUNCH_PACKAGE
    source = SRC / LAUNCH_PACKAGE / 'foxglove' / 'flexlink.json'
    assert (share / 'foxglove' / 'flexlink.json').read_bytes() == source.read_bytes()


# --- RViz: the configuration a full ROS 2 install opens (rviz2 is not on PyPI) ---------------

RVIZ_CONFIG = SRC / 'flexlink_plant' / 'rviz' / 'flexlink.rviz'


def test_rviz_config_shows_beam_marker_in_the_plants_frame():
    from flexlink_msgs_py import contract
    document = yaml.safe_load(RVIZ_CONFIG.read_text())
    manager = document['Visualization Manager']
    assert manager['Global Options']['Fixed Frame'] == contract.WORLD_FRAME == 'world'
    (markers,) = [d for d in manager['Displays']
                  if d['Class'] == 'rviz_default_plugins/MarkerArray']
    assert markers['Enabled'] is True
    topic = markers['Topic']
    assert topic['Value'] == '/' + contract.BEAM_MARKER.name
    assert contract.BEAM_MARKER.msgtype == 'visualization_msgs/msg/MarkerArray'
    # A subscription RViz makes must match the plant's publisher (reliable, volatile).
    assert topic['Reliability Policy'].lower() == contract.QOS_DESCRIPTION['reliability']
    assert topic['Durability Policy'].lower() == contract.QOS_DESCRIPTION['durability']
    assert topic['History Policy'].lower().replace(' ', '_') == \
        contract.QOS_DESCRIPTION['history']
    # The namespaces the plant's markers use (plant_node._marker): both shown.
    source = (SRC / 'flexlink_plant' / 'flexlink_plant' / 'nodes' / 'plant_node.py').read_text()
    assert 'link.header.frame_id = contract.WORLD_FRAME' in source
    assert "= 'link', 0, Marker.LINE_STRIP" in source and "= 'wall', 1, Marker.CUBE" in source
    assert markers['Namespaces'] == {'link': True, 'wall': True}
    assert manager['Views']['Current']['Target Frame'] == contract.WORLD_FRAME


def test_rviz_config_installed(install):
    installed = install / 'flexlink_plant' / 'share' / 'flexlink_plant' / 'rviz' / 'flexlink.rviz'
    assert installed.read_bytes() == RVIZ_CONFIG.read_bytes()
