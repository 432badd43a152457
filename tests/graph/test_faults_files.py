"""Fault: malformed scenario and parameter files are refused before anything starts.

``flexlink run``, ``flexlink batch`` and the nodes' ``--params-file`` name the file, the key and
the rule, exit 2 and leave no run folder behind.
"""

from pathlib import Path
import subprocess

import pytest

from support.rosgraph import executable

REPO = Path(__file__).resolve().parents[2]
CASE_A = (REPO / 'scenarios' / 'case_a.yaml').read_text()

SCENARIOS = {
    # name: (file text, words the message must hold)
    'malformed': ('name: x\nduration: [1.0\n', ['not valid YAML']),
    'unknown_key': (CASE_A.replace('duration: 5.0', 'duration: 5.0\nbogus: 1'),
                    ['bogus', 'unknown key']),
    'unknown_parameter': (CASE_A.replace('wall.damping: 0.0', 'wall.dampin: 0.0'),
                          ['wall.dampin']),
    'wrong_type': (CASE_A.replace('wall.stiffness: 100.0', 'wall.stiffness: soft'),
                   ['wall.stiffness', 'must be a float']),
    'out_of_range': (CASE_A.replace('impedance.stiffness: 16.0', 'impedance.stiffness: -16.0'),
                     ['impedance.stiffness', '-16.0']),
}

PARAMS_FILES = {
    'malformed': ('flexlink_plant: [\n', ['not valid YAML']),
    'unknown_key': ('flexlink_plant:\n  ros__parameters:\n    wall.stifness: 1.0\n',
                    ['wall.stifness', 'unknown parameter']),
    'wrong_type': ('flexlink_plant:\n  ros__parameters:\n    wall.stiffness: soft\n',
                   ['wall.stiffness', 'must be a float']),
    'negative': ('impedance_controller:\n  ros__parameters:\n    impedance.mass: -0.1\n',
                 ['impedance.mass', '-0.1']),
}


def flexlink(*args, cwd=None):
    return subprocess.run([executable('flexlink'), *args], capture_output=True, text=True,
                          timeout=300, cwd=cwd or REPO)


@pytest.mark.parametrize('command', ['run', 'batch'])
@pytest.mark.parametrize('case', sorted(SCENARIOS))
def test_bad_scenario_file_refused_with_file_key_and_rule(tmp_path, command, case):
    text, words = SCENARIOS[case]
    path = tmp_path / f'{case}.yaml'
    path.write_text(text)
    result = flexlink(command, str(path), '--output', str(tmp_path / 'never'))
    assert result.returncode == 2, result.stdout + result.stderr
    assert f'{case}.yaml' in result.stderr
    for word in words:
        assert word in result.stderr, (word, result.stderr)
    assert 'Traceback' not in result.stderr
    assert not (tmp_path / 'never').exists()


@pytest.mark.parametrize('command', ['run', 'batch'])
@pytest.mark.parametrize('case', sorted(PARAMS_FILES))
def test_bad_params_file_refused_by_the_cli(tmp_path, command, case):
    text, words = PARAMS_FILES[case]
    path = tmp_path / f'{case}_params.yaml'
    path.write_text(text)
    scenario = tmp_path / 'case_a.yaml'
    scenario.write_text(CASE_A)
    result = flexlink(command, str(scenario), '--params-file', str(path), '--output',
                      str(tmp_path / 'never'))
    assert result.returncode == 2, result.stdout + result.stderr
    assert f'{case}_params.yaml' in result.stderr
    for word in words:
        assert word in result.stderr, (word, result.stderr)
    assert not (tmp_path / 'never').exists()


NODE_FILES = {
    'plant_node': [
        ('flexlink_plant:\n  ros__parameters:\n    wall.stiffness: -1.0\n', 'wall.stiffness'),
        ('flexlink_plant:\n  ros__parameters:\n    wall.stiffness: soft\n', 'wall.stiffness'),
        ('flexlink_plant:\n  ros__parameters:\n    plant.step: .nan\n', 'plant.step'),
        ('flexlink_plant:\n  ros__parameters:\n    plant.clock: sometimes\n', 'plant.clock'),
        ('flexlink_plant: [\n', 'params file'),
    ],
    'controller_node': [
        ('impedance_controller:\n  ros__parameters:\n    impedance.stiffness: -1.0\n',
         'impedance.stiffness'),
        ('impedance_controller:\n  ros__parameters:\n    reaching.alpha: 3000.0\n',
         'spectral radius'),
    ],
}


@pytest.mark.parametrize('exe, index', [(exe, i) for exe, cases in sorted(NODE_FILES.items())
                                        for i in range(len(cases))])
def test_node_params_file_refused_with_a_message(tmp_path, exe, index):
    text, word = NODE_FILES[exe][index]
    path = tmp_path / f'{exe}_params.yaml'
    path.write_text(text)
    result = subprocess.run([executable(exe), '--ros-args', '--params-file', str(path)],
                            capture_output=True, text=True, timeout=120)
    output = result.stdout + result.stderr
    assert result.returncode == 2, output
    assert 'initial parameters refused' in output and word in output, output
    assert str(path) in output
    assert 'Traceback' not in output


def test_scenario_node_refuses_a_bad_scenario_file(tmp_path):
    path = tmp_path / 'bad.yaml'
    path.write_text(CASE_A.replace('duration: 5.0', 'duration: -5.0'))
    result = subprocess.run([executable('scenario_node'), '--ros-args', '-p',
                             f'scenario_file:={path}'], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 2, result.stdout + result.stderr
    assert 'bad.yaml' in result.stderr and 'duration' in result.stderr
    assert 'Traceback' not in result.stderr


@pytest.mark.parametrize('exe, arguments, needle', [
    ('plant_node', ['--params-file', 'flexlink_plant:\n  ros__parameters:\n    wall: '
                                     '{stiffnes: 5.0}\n'], 'did you mean wall.stiffness?'),
    ('plant_node', ['--params-file', 'flexlink_plant:\n  ros__parameters:\n    wall.stiffness: '
                                     '5.0\n    wall.stiffness: 6.0\n'], 'given twice'),
    ('controller_node', ['-p', 'impedance.stifness:=3.0'], 'did you mean impedance.stiffness?'),
    ('foxglove_server', ['-p', 'prot:=0'], 'did you mean port?'),
    ('foxglove_server', ['--params-file', 'foxglove_server:\n  ros__parameters:\n    '
                                          'client_backlg: 16\n'],
     'did you mean client_backlog?'),
    ('foxglove_server', ['--params-file', 'foxglove_sever:\n  ros__parameters: {}\n'],
     'did you mean foxglove_server?'),
])
def test_nodes_read_their_arguments_with_the_rules_of_the_command_line(
        tmp_path, exe, arguments, needle):
    # A node started by hand accepted what the command line refuses, and ran.
    path = tmp_path / 'by_hand.yaml'
    if arguments[0] == '--params-file':
        path.write_text(arguments[1])
        arguments = ['--params-file', str(path)]
    result = subprocess.run([executable(exe), '--ros-args', *arguments], capture_output=True,
                            text=True, timeout=120)
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2, result.stdout + result.stderr
    assert len(lines) == 1 and needle in lines[0] and 'Traceback' not in result.stderr, lines
    if arguments[0] == '--params-file':
        assert str(path) in lines[0]
