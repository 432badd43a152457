"""flexlink_msgs_py.paramfile: parameter files matched as ROS matches them, plus flexlink rules.

The matching itself is checked against rclpy in ``tests/test_ros_conventions.py``; here the
rules without ROS: sections for nodes of the graph only, known parameter names only, one
namespace per run, and the nodes' start-up arguments read with the command line's rules.
"""

from pathlib import Path

import pytest

from flexlink_impedance_controller.cli.main import main
from flexlink_impedance_controller.runs.parameters import CONTROLLER_NODE, PLANT_NODE, resolve_run
from flexlink_impedance_controller.scenario.schema import load_scenario
from flexlink_impedance_controller.design.settings import CONTROLLER_NODE_SPECS
from flexlink_msgs_py.paramfile import (
    check_graph_file, check_node_arguments, GRAPH_NODES, graph_parameter_names,
    node_parameter_names, ParameterFileError, read_parameter_file, ros_arguments)
from flexlink_msgs_py.params import load_params_file
from flexlink_plant.params import PLANT_SPECS

REPO = Path(__file__).resolve().parents[3]
CASE_A = str(REPO / 'scenarios' / 'case_a.yaml')
CONFIG = REPO / 'ros_ws' / 'src' / 'flexlink_plant' / 'config' / 'flexlink.yaml'


def write(tmp_path, text, name='params.yaml'):
    path = tmp_path / name
    path.write_text(text)
    return path


def one_line(err, *needles):
    lines = err.strip().splitlines()
    assert len(lines) == 1 and 'Traceback' not in err, err
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])


def test_sections_apply_in_file_order_with_the_ros_wildcards(tmp_path):
    path = write(tmp_path, '/**:\n  ros__parameters:\n    a: 1\n    b: 1\n'
                 '/**/node:\n  ros__parameters:\n    b: 2\n    c: 2\n'
                 '/*/node:\n  ros__parameters:\n    c: 3\n'
                 'arm1:\n  node:\n    ros__parameters:\n      d: 4\n'
                 'node:\n  ros__parameters:\n    e: 5\n')
    sections = read_parameter_file(path)
    assert [s.name for s in sections.sections] == ['/**', '/**/node', '/*/node', '/arm1/node',
                                                   '/node']

    def values(fqn):
        return {name: value for name, (value, _) in sections.overrides_for(fqn).items()}
    assert values('/node') == {'a': 1, 'b': 2, 'c': 2, 'e': 5}  # ** spans no namespace too
    assert values('/arm1/node') == {'a': 1, 'b': 2, 'c': 3, 'd': 4}
    assert values('/arm1/sub/node') == {'a': 1, 'b': 2, 'c': 2}  # * spans one name only
    assert values('/arm1/other') == {'a': 1, 'b': 1}


def test_a_section_for_no_node_of_the_graph_is_refused_with_the_nearest_name(tmp_path,
                                                                             capsys):
    # A typo in a node name was ignored without a word: the run took the defaults.
    path = write(tmp_path, 'impedance_controler:\n  ros__parameters:\n'
                 '    impedance: {stiffness: 3.0}\n')
    for command in (['batch', CASE_A, '--duration', '0.01', '--output', str(tmp_path / 'b')],
                    ['run', CASE_A, '--output', str(tmp_path / 'r')],
                    ['design'], ['sweep', '--points', '4', '--output', str(tmp_path / 's')]):
        assert main(command + ['--params-file', str(path)]) == 2, command
        one_line(capsys.readouterr().err, str(path), "'impedance_controler'",
                 'did you mean impedance_controller?')
    assert not any(tmp_path.glob('[brs]'))


def test_a_namespaced_section_is_applied_by_the_run(tmp_path):
    path = write(tmp_path, '/arm1/impedance_controller:\n  ros__parameters:\n'
                 '    impedance: {stiffness: 12.5}\n'
                 '/arm1/flexlink_plant:\n  ros__parameters:\n    wall.stiffness: 300.0\n')
    parameters = resolve_run(load_scenario(CASE_A), params_file=path, duration=0.01,
                             check_design=False)
    assert parameters.plant['wall.stiffness'] == 100.0  # the scenario's value wins
    assert parameters.controller['impedance.stiffness'] == 16.0  # ... over the file's
    assert load_params_file(path, [CONTROLLER_NODE], CONTROLLER_NODE_SPECS) == {
        'impedance.stiffness': 12.5}
    assert load_params_file(path, [PLANT_NODE], PLANT_SPECS) == {'wall.stiffness': 300.0}


@pytest.mark.parametrize('text, needle', [
    ('/arm1/flexlink_plant:\n  ros__parameters:\n    wall.position: 0.2\n'
     '/arm2/flexlink_plant:\n  ros__parameters:\n    wall.position: 0.3\n',
     'namespaces /arm1, /arm2'),
    ('flexlink_plant:\n  ros__parameters:\n    wall.position: 0.2\n'
     '/arm1/impedance_controller:\n  ros__parameters:\n    impedance.mass: 0.1\n',
     'namespaces /, /arm1'),
    ('/*/flexlink_plant:\n  ros__parameters:\n    wall.position: 0.2\n',
     'applies to no node of a graph in the root namespace'),
    ('/**:\n  ros__parameters:\n    wall: {stiffnes: 5.0}\n',
     "unknown parameter 'wall.stiffnes': not a parameter of any flexlink node (did you mean "
     'wall.stiffness?)'),
    ('/**/impedance_controller:\n  ros__parameters:\n    wall.stiffness: 5.0\n',
     "unknown parameter 'wall.stiffness': not a parameter of impedance_controller"),
    ('/arm 1/flexlink_plant:\n  ros__parameters: {}\n', 'is not a node name'),
    ('flexlink_plant:\n  ros__parameters: [1]\n', 'ros__parameters must be a mapping'),
    ('flexlink_plant:\n  ros__parameters: {}\n  extra: 1\n', 'only ros__parameters'),
    ('7:\n  ros__parameters: {}\n', 'section names must be node names'),
    ('[1, 2]\n', 'expected a mapping of node names'),
])
def test_files_a_run_cannot_use_are_refused_naming_the_file(tmp_path, text, needle):
    path = write(tmp_path, text)
    with pytest.raises(ParameterFileError) as error:
        check_graph_file(read_parameter_file(path))
    assert str(error.value).startswith(f'{path}: ') and needle in str(error.value)


def test_parameters_of_other_nodes_are_taken_from_a_shared_section(tmp_path):
    path = write(tmp_path, '/**:\n  ros__parameters:\n    impedance.mass: 0.1\n'
                 '    scenario_file: x.yaml\n    use_sim_time: false\n    wall.damping: 1.0\n')
    assert check_graph_file(read_parameter_file(path)) == ''
    assert load_params_file(path, [PLANT_NODE], PLANT_SPECS) == {'wall.damping': 1.0}


def test_the_names_of_every_node_come_from_its_declarations():
    assert set(GRAPH_NODES) == {'flexlink_plant', 'impedance_controller', 'scenario',
                                'bag_recorder', 'bag_player'}
    assert {s.name for s in PLANT_SPECS} < node_parameter_names('flexlink_plant')
    assert {s.name for s in CONTROLLER_NODE_SPECS} < node_parameter_names('impedance_controller')
    assert 'use_sim_time' in graph_parameter_names()


def test_ros_arguments_are_read_from_ros_args_blocks_only():
    args = ['node', 'x', '--params-file', 'not.yaml', '--ros-args', '-r', '__ns:=/a', '-p',
            'a.b:=1', '--params-file', 'f.yaml', '--', '-p', 'c:=2', '--ros-args', '--param',
            'd:=[1, 2]']
    assert ros_arguments(args) == [('param', 'a.b', '1'), ('file', 'f.yaml'),
                                   ('param', 'd', '[1, 2]')]


@pytest.mark.parametrize('arguments, needle', [
    (['-p', 'wall.stifness:=3.0'], "unknown parameter 'wall.stifness' of flexlink_plant "
                                   '(did you mean wall.stiffness?)'),
    (['-p', 'impedance.mass:=3.0'], "unknown parameter 'impedance.mass' of flexlink_plant"),
    (['--params-file', 'SHARED'], "'/**': unknown parameter 'wall.stifness'"),
    (['--params-file', 'TWICE'], "key 'wall.stiffness' given twice"),
    (['--params-file', 'BIG'], 'at most 1048576 bytes'),
    (['--params-file', 'TYPO'], "no node of the flexlink graph is named 'flexlink_plnt'"),
])
def test_node_arguments_are_read_with_the_rules_of_the_command_line(tmp_path, arguments,
                                                                    needle):
    files = {'SHARED': '/**:\n  ros__parameters:\n    wall: {stifness: 5.0}\n',
             'TWICE': 'flexlink_plant:\n  ros__parameters:\n    wall.stiffness: 5.0\n'
                      '    wall.stiffness: 6.0\n',
             'BIG': '/**:\n  ros__parameters: {}\n' + '#' * (2 << 20) + '\n',
             'TYPO': 'flexlink_plnt:\n  ros__parameters: {}\n'}
    arguments = [str(write(tmp_path, files[a], f'{a}.yaml')) if a in files else a
                 for a in arguments]
    own = node_parameter_names('flexlink_plant')
    with pytest.raises(ParameterFileError) as error:
        check_node_arguments(['plant_node', '--ros-args', *arguments], '/flexlink_plant', own)
    assert needle in str(error.value)


def test_node_arguments_of_the_shipped_file_and_other_nodes_sections_pass(tmp_path):
    other = write(tmp_path, '/arm2/flexlink_plant:\n  ros__parameters:\n    bogus: 1\n')
    for node in ('flexlink_plant', 'impedance_controller'):
        for fqn in (f'/{node}', f'/arm1/{node}'):
            # /arm2's plant section is another graph's: only its node name is checked here.
            check_node_arguments(['x', '--ros-args', '--params-file', str(CONFIG),
                                  '--params-file', str(other), '-p', 'use_sim_time:=false'],
                                 fqn, node_parameter_names(node))


def test_a_node_beside_the_graph_takes_its_own_parameters_from_a_shared_section(tmp_path):
    # The viewer (foxglove_server) is no node of the graph: a /** section may set its port,
    # which no graph node declares; a typo there is still refused, and so is its port for
    # a node of the graph.
    viewer = frozenset({'host', 'port', 'queue_frames', 'client_backlog', 'use_sim_time'})
    shared = write(tmp_path, '/**:\n  ros__parameters:\n    port: 9000\n', 'shared.yaml')
    check_node_arguments(['x', '--ros-args', '--params-file', str(shared)],
                         '/foxglove_server', viewer)
    with pytest.raises(ParameterFileError, match="unknown parameter 'port'"):
        check_node_arguments(['x', '--ros-args', '--params-file', str(shared)],
                             '/flexlink_plant', node_parameter_names('flexlink_plant'))
    typo = write(tmp_path, '/**:\n  ros__parameters:\n    prot: 9000\n', 'typo.yaml')
    with pytest.raises(ParameterFileError, match="unknown parameter 'prot'.*did you mean port"):
        check_node_arguments(['x', '--ros-args', '--params-file', str(typo)],
                             '/foxglove_server', viewer)
