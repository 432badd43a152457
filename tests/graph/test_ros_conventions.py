"""What a ROS user's tools see of the nodes: parameter values, use_sim_time, the by-hand file.

``ros2 param get/dump/load`` read and write what the GetParameters / ListParameters services
give; these tests call the same services (ros2cli is not on PyPI here).
"""

from pathlib import Path
import subprocess

import pytest
from rclpy._rclpy_pybind11 import NodeNameNonExistentError
import yaml

from flexlink_impedance_controller.design.settings import CONTROLLER_NODE_SPECS
from flexlink_msgs_py.params import load_params_file
from flexlink_plant.params import PLANT_SPECS
from support.rosgraph import executable

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / 'ros_ws' / 'src' / 'flexlink_plant' / 'config' / 'flexlink.yaml'


def test_every_parameter_has_a_value_ros_can_store(graph, tmp_path):
    # An empty array has no ROS type: get, dump and load would carry nothing. Every list
    # default is non-empty; vibration.poles = [0.0] means "use vibration.alpha".
    for spec in PLANT_SPECS + CONTROLLER_NODE_SPECS:
        assert spec.default is not None and spec.default != [], spec.name
    graph.start('controller_node')
    values = graph.get_parameters('impedance_controller',
                                  [spec.name for spec in CONTROLLER_NODE_SPECS], timeout=60)
    plain = {name: list(value) if hasattr(value, 'tolist') or type(value).__name__ == 'array'
             else value for name, value in values.items()}
    for spec in CONTROLLER_NODE_SPECS:
        assert plain[spec.name] == spec.default, spec.name
    values = plain
    # A dump written from those values loads back unchanged (the round trip of
    # ros2 param dump / ros2 param load).
    dump = tmp_path / 'dump.yaml'
    dump.write_text(yaml.safe_dump({'impedance_controller': {'ros__parameters': values}}))
    assert load_params_file(dump, ['impedance_controller'], CONTROLLER_NODE_SPECS) == values


def test_plant_refuses_use_sim_time_with_a_reason(graph):
    result = subprocess.run([executable('plant_node'), '--ros-args', '-p', 'use_sim_time:=true'],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and 'use_sim_time = true refused' in lines[0] and \
        'time source' in lines[0]
    graph.start('plant_node')
    results = graph.set_parameters('flexlink_plant', {'use_sim_time': True}, timeout=60)
    assert not results[0].successful and 'time source' in results[0].reason


def test_graph_runs_with_sim_time_on_every_node_but_the_plant(graph, tmp_path):
    # Controller, scenario and recorder on the plant's clock: their wall-time timers
    # (watchdogs, start-up polls) run on the steady clock, so nothing waits on a clock that
    # only the running loop advances.
    sim = ['-p', 'use_sim_time:=true']
    bag = tmp_path / 'bag'
    graph.start('plant_node', '--params-file', str(CONFIG))
    graph.start('controller_node', '--params-file', str(CONFIG), *sim)
    graph.start('bag_recorder', '-p', f'output:={bag}', '-p',
                f'scenario_file:={REPO / "scenarios" / "case_a.yaml"}', *sim)
    scenario = graph.start('scenario_node', '-p',
                           f'scenario_file:={REPO / "scenarios" / "case_a.yaml"}', '-p',
                           'duration:=0.3', *sim)
    assert graph.spin_until(lambda: scenario.poll() is not None, 180)
    assert scenario.returncode == 0


def test_by_hand_parameter_file_matches_the_tables():
    # Every value of config/flexlink.yaml is a declared parameter with a valid value, the
    # shared ones in /**, and the plant waits for the recorder as flexlink run does.
    plant = load_params_file(CONFIG, ['flexlink_plant'], PLANT_SPECS)
    controller = load_params_file(CONFIG, ['impedance_controller'], CONTROLLER_NODE_SPECS)
    for name in ('plant.step', 'plant.modes', 'control.period', 'beam.tip_mass'):
        assert plant[name] == controller[name]
    assert plant['sync.recorder_window'] > 0


@pytest.mark.parametrize('node', ['plant_node', 'controller_node'])
def test_parameters_are_described_with_units_and_ranges(graph, node):
    from rcl_interfaces.srv import DescribeParameters
    graph.start(node)
    name = 'flexlink_plant' if node == 'plant_node' else 'impedance_controller'
    specs = PLANT_SPECS if node == 'plant_node' else CONTROLLER_NODE_SPECS
    response = graph._call(DescribeParameters, f'{name}/describe_parameters',
                           DescribeParameters.Request(names=[s.name for s in specs]), 60)
    for spec, descriptor in zip(specs, response.descriptors):
        assert descriptor.description and descriptor.read_only == spec.read_only
        assert descriptor.additional_constraints == spec.rule()


def test_reset_starts_a_clean_lockstep_exchange(graph):
    from std_srvs.srv import Trigger
    from flexlink_msgs_py import contract
    from flexlink_msgs_py.ros.qos import qos_profile
    qos = qos_profile()
    stop_at = 100 * 1_000_000
    tips, faults, answered = {}, [], set()
    publisher = graph.node.create_publisher(contract.COMMAND.python_class,
                                            contract.COMMAND.name, qos)

    def on_tip(msg):
        t_ns, x, _ = contract.read_tip_state(msg)
        tips.setdefault(t_ns, []).append(x)
        if t_ns not in answered and (t_ns < stop_at or t_ns > stop_at):
            answered.add(t_ns)
            publisher.publish(contract.build_command(t_ns, 2.0))  # a hub acceleration
    graph.node.create_subscription(contract.TIP_STATE.python_class, contract.TIP_STATE.name,
                                   on_tip, qos)
    graph.node.create_subscription(contract.PLANT_FAULTS.python_class,
                                   contract.PLANT_FAULTS.name,
                                   lambda msg: faults.extend(contract.read_events(msg)[1]), qos)
    graph.start('plant_node', '-p', 'lockstep.start_delay:=0.2', '-p', 'wall.enabled:=false')
    assert graph.spin_until(lambda: stop_at in tips, 60)
    moved = tips[stop_at][0]
    response = graph._call(Trigger, 'flexlink_plant/reset', Trigger.Request(), 30)
    assert response.success
    after = stop_at + 1_000_000
    assert graph.spin_until(lambda: after + 2_000_000 in tips, 60)
    assert abs(moved - 0.08) > 1e-6  # the link had moved before the reset
    assert tips[after][0] == pytest.approx(0.08, abs=1e-12)  # the reset state, a new stamp
    stamps = sorted(tips)
    assert stamps == sorted(set(stamps)) and all(len(set(tips[t])) == 1 for t in stamps)
    assert not [f for f in faults if f['name'].endswith('_command')], faults


def test_by_hand_graph_records_every_message_and_ends_by_itself(graph, tmp_path):
    # The README's four commands: every node ends by itself after the scenario's end, the
    # bag holds every step, and it equals the batch run.
    import numpy as np
    from flexlink_impedance_controller.runs.bag_data import run_from_bag
    from flexlink_impedance_controller.runs.reference_engine import run_batch
    from flexlink_impedance_controller.scenario.schema import load_scenario
    case_a = REPO / 'scenarios' / 'case_a.yaml'
    bag = tmp_path / 'by_hand'
    processes = [
        graph.start('plant_node', '--params-file', str(CONFIG)),
        graph.start('controller_node', '--params-file', str(CONFIG)),
        graph.start('bag_recorder', '-p', f'output:={bag}', '-p', f'scenario_file:={case_a}'),
        graph.start('scenario_node', '-p', f'scenario_file:={case_a}', '-p', 'duration:=0.5'),
    ]
    assert graph.spin_until(lambda: all(p.poll() is not None for p in processes), 180), \
        [p.poll() for p in processes]
    assert [p.returncode for p in processes] == [0, 0, 0, 0]
    run = run_from_bag(bag)
    reference = run_batch(load_scenario(case_a), duration=0.5).run
    assert run.t.size == 501 and run.metadata['gaps'] == []
    for name in ('theta', 'q', 'x', 'force', 'u', 'x_d'):
        np.testing.assert_array_equal(getattr(run, name), getattr(reference, name), name)


@pytest.mark.parametrize('steps', [50, 400])
def test_sigint_while_nodes_publish_exits_cleanly(graph, tmp_path, steps):
    # SIGINT at a moment when every node is publishing: no "publisher's context is invalid".
    import signal
    import time
    from flexlink_msgs_py import contract
    from flexlink_msgs_py.ros.qos import qos_profile
    seen = []
    graph.node.create_subscription(contract.COMMAND.python_class, contract.COMMAND.name,
                                   lambda msg: seen.append(1), qos_profile())
    case_a = REPO / 'scenarios' / 'case_a.yaml'
    logs = {name: tmp_path / f'{name}.log' for name in ('plant', 'controller', 'scenario')}
    processes = {
        'plant': graph.start('plant_node', log=logs['plant']),  # no recorder: no flow control
        'controller': graph.start('controller_node', '--params-file', str(CONFIG),
                                  log=logs['controller']),
        'scenario': graph.start('scenario_node', '-p', f'scenario_file:={case_a}', '-p',
                                'duration:=30.0', log=logs['scenario']),
    }
    assert graph.spin_until(lambda: len(seen) >= steps, 120)
    for process in processes.values():
        process.send_signal(signal.SIGINT)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and any(p.poll() is None for p in processes.values()):
        graph.spin_until(lambda: False, 0.1)
    assert processes['scenario'].returncode == 130
    assert processes['plant'].returncode == 0 and processes['controller'].returncode == 0
    for name, log in logs.items():
        text = log.read_text(errors='replace')
        assert 'Traceback' not in text and 'RCLError' not in text, (name, text[-2000:])


MATCHED = ('/**:\n  ros__parameters:\n    a: 1\n    b: 1\n    c: 1\n    d: 1\n'
           '/**/flexlink_plant:\n  ros__parameters:\n    b: 2\n    c: 2\n'
           '/*/flexlink_plant:\n  ros__parameters:\n    c: 3\n'
           'arm1:\n  flexlink_plant:\n    ros__parameters:\n      d: 4\n'
           '/arm1/*:\n  ros__parameters:\n    e: 5\n'
           'flexlink_plant:\n  ros__parameters:\n    a: 6\n'
           '/**/impedance_controller:\n  ros__parameters:\n    b: 7\n')


@pytest.mark.parametrize('fqn', ['/flexlink_plant', '/arm1/flexlink_plant',
                                 '/arm1/sub/flexlink_plant', '/arm2/flexlink_plant',
                                 '/arm1/impedance_controller', '/impedance_controller'])
def test_parameter_files_match_nodes_as_rclpy_does(tmp_path, fqn):
    # flexlink's reader (the command line, the nodes' checks) against rclpy's own matching,
    # in this process: wildcards, nested namespaces, the file's order.
    import rclpy
    from rclpy.node import Node
    from flexlink_msgs_py.paramfile import read_parameter_file
    path = tmp_path / 'matched.yaml'
    path.write_text(MATCHED)
    context = rclpy.Context()
    rclpy.init(context=context, args=['--ros-args', '--params-file', str(path), '-p', 'f:=9'])
    try:
        namespace, _, name = fqn.rpartition('/')
        node = Node(name, namespace=namespace or '/', context=context,
                    automatically_declare_parameters_from_overrides=True)
        by_rclpy = {k: p.value for k, p in node._parameters.items()
                    if k not in ('use_sim_time', 'start_type_description_service')}
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    ours = {k: v for k, (v, _) in read_parameter_file(path).overrides_for(fqn).items()}
    assert dict(ours, f=9) == by_rclpy


def _launched_nodes():
    """What scenario.launch.py gives each node: (parameter file?, use_sim_time?, remappings)."""
    import ast
    source = (REPO / 'ros_ws' / 'src' / 'flexlink_impedance_controller' / 'launch' /
              'scenario.launch.py').read_text()
    tree = ast.parse(source)
    assigned = {node.targets[0].id: node.value for node in ast.walk(tree)
                if isinstance(node, ast.Assign) and isinstance(node.targets[0], ast.Name)}
    nodes = {}
    for call in ast.walk(tree):
        if not (isinstance(call, ast.Call) and getattr(call.func, 'id', None) == 'Node'):
            continue
        keywords = {k.arg: k.value for k in call.keywords}
        parameters = ast.unparse(keywords['parameters'])
        remappings = keywords.get('remappings')
        if isinstance(remappings, ast.Name):
            remappings = assigned[remappings.id]
        nodes[keywords['executable'].value] = (
            'flexlink_yaml' in parameters, "'use_sim_time'" in parameters,
            ast.literal_eval(remappings) if remappings is not None else [])
    return nodes


def test_a_namespaced_launch_gets_the_root_parameters_and_its_own_clock(graph):
    # As scenario.launch.py namespace:=arm1 use_sim_time:=true starts them: -r __ns:=/arm1,
    # flexlink.yaml, the launch file's remappings.
    launched = _launched_nodes()
    assert launched['plant_node'][0] and not launched['plant_node'][1]
    for exe in ('controller_node', 'scenario_node', 'bag_recorder'):
        assert launched[exe][1] and ('/clock', 'clock') in launched[exe][2], exe

    def arguments(exe):
        uses_file, sim_time, remappings = launched[exe]
        args = ['-r', '__ns:=/arm1']
        args += ['--params-file', str(CONFIG)] if uses_file else []
        args += ['-p', 'use_sim_time:=true'] if sim_time else []
        return args + [a for old, new in remappings for a in ('-r', f'{old}:={new}')]
    graph.start('plant_node', *arguments('plant_node'))
    graph.start('controller_node', *arguments('controller_node'))
    for node, specs in (('flexlink_plant', PLANT_SPECS),
                        ('impedance_controller', CONTROLLER_NODE_SPECS)):
        expected = load_params_file(CONFIG, [node], specs)
        found = graph.get_parameters(f'/arm1/{node}', list(expected), timeout=60)
        assert found == expected, node
    assert expected['impedance.stiffness'] == 16.0
    assert graph.get_parameters('/arm1/flexlink_plant',
                                ['sync.recorder_window'])['sync.recorder_window'] == 500

    def clock_topics():
        # The node answered its parameter services, but the test's graph cache may not list
        # it yet (discovery of the node's own entity, on a loaded machine): nothing seen yet.
        try:
            subscribed = graph.node.get_subscriber_names_and_types_by_node(
                'impedance_controller', '/arm1')
        except NodeNameNonExistentError:
            return set()
        return {name for name, _ in subscribed if name.endswith('clock')}
    assert graph.spin_until(lambda: clock_topics(), 30)
    assert clock_topics() == {'/arm1/clock'}  # the plant's, not the root graph's /clock
