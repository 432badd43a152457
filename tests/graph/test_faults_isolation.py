"""Concurrency: graphs on one machine kept apart by domain id or by namespace.

(a) Two ``flexlink run`` in two ROS domains at once (different scenarios and durations):
each bag holds exactly its own steps and its own scenario, and a node in domain A sees
neither a topic nor a node of domain B, nor any of B's later stamps.

(b) Two plant + controller pairs in one domain under the namespaces ``/a`` and ``/b`` (the
contract's topic names are relative), with different walls, each driven by a test node in
its namespace: each pair's states are exactly those of its own reference loop (run on the
cores without ROS), so nothing mixed. The clock topic is relative too: the plant of ``/a``
publishes ``/a/clock``, the one of ``/b`` ``/b/clock``.
"""

import os
from pathlib import Path
import subprocess
import time

import numpy as np
import pytest
import yaml
import rclpy
from rclpy.node import Node

from flexlink_impedance_controller.control.core import ControllerCore
from flexlink_impedance_controller.design.settings import CONTROLLER_NODE_SPECS
from flexlink_msgs_py import contract
from flexlink_msgs_py.bag import io as bag
from flexlink_msgs_py.ros.qos import qos_profile
from flexlink_plant.model import ModalModel
from flexlink_plant.plant import FlexiblePlant
from flexlink_plant.contact import WallParameters

from support.rosgraph import executable, RosGraph

REPO = Path(__file__).resolve().parents[2]
STEP_NS = 1_000_000


def domain_ids():
    """Two ids in 1..100 from the process id, apart from conftest's ``1 + pid % 100``.

    Used only for the two runs' own environments (``env=``) and contexts: the session's domain
    is left as conftest set it.
    """
    pid = os.getpid()
    return 1 + (pid + 25) % 100, 1 + (pid + 75) % 100


# --- (a) domains ---------------------------------------------------------------------------

RUNS = {'a': ('case_a.yaml', 0.4), 'b': ('case_b.yaml', 0.7)}


def test_two_domains_do_not_see_each_other(tmp_path):
    ids = dict(zip(RUNS, domain_ids()))
    assert len(set(ids.values()) | {1 + os.getpid() % 100}) == 3
    contexts, nodes, processes = {}, {}, {}
    received = {name: [] for name in RUNS}
    try:
        for name, domain in ids.items():
            context = rclpy.Context()
            rclpy.init(context=context, domain_id=domain)
            contexts[name] = context
            node = Node(f'isolation_watcher_{name}', context=context)
            nodes[name] = node
            # A topic only this domain has: the other one must never list it.
            node.create_publisher(contract.CLOCK.python_class, f'only_in_{name}', 10)
            node.create_subscription(contract.JOINT_STATES.python_class,
                                     contract.JOINT_STATES.name,
                                     lambda msg, n=name: received[n].append(
                                         contract.stamp_to_ns(msg.header.stamp)),
                                     qos_profile())
        executor = rclpy.executors.SingleThreadedExecutor(context=contexts['a'])
        executor.add_node(nodes['a'])
        executor_b = rclpy.executors.SingleThreadedExecutor(context=contexts['b'])
        executor_b.add_node(nodes['b'])
        for name, (scenario, duration) in RUNS.items():
            env = dict(os.environ, ROS_DOMAIN_ID=str(ids[name]))
            processes[name] = subprocess.Popen(
                [executable('flexlink'), 'run', str(REPO / 'scenarios' / scenario),
                 '--duration', str(duration), '--output', str(tmp_path / name),
                 '--no-analyze'], cwd=REPO, env=env, stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT)
        seen = {name: set() for name in RUNS}
        deadline = time.monotonic() + 300
        while any(p.poll() is None for p in processes.values()) and \
                time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
            executor_b.spin_once(timeout_sec=0.01)
            for name, node in nodes.items():
                seen[name] |= {topic for topic, _ in node.get_topic_names_and_types()}
                seen[name] |= {f'node:{n}' for n in node.get_node_names()}
        for name, process in processes.items():
            out = process.communicate(timeout=60)[0].decode(errors='replace')
            assert process.returncode == 0, (name, out[-3000:])
    finally:
        for process in processes.values():
            if process.poll() is None:
                process.kill()
                process.wait()
        for name, node in nodes.items():
            node.destroy_node()
            rclpy.try_shutdown(context=contexts[name])

    for name, other in (('a', 'b'), ('b', 'a')):
        # Discovery works inside the domain: the run's topics are seen ...
        assert '/joint_states' in seen[name] and f'/only_in_{name}' in seen[name]
        # ... and nothing of the other domain is.
        assert f'/only_in_{other}' not in seen[name], name
        assert f'node:isolation_watcher_{other}' not in seen[name], name
    # The watcher of the shorter run never got a stamp of the longer one.
    assert max(received['a'], default=0) <= contract.seconds_to_ns(RUNS['a'][1])
    for name, (scenario, duration) in RUNS.items():
        path = tmp_path / name / 'bag'
        steps = int(round(duration * 1e9)) // STEP_NS
        topics = bag.read_bag(path)
        stamps = [contract.stamp_to_ns(m.header.stamp)
                  for _, m in topics[contract.JOINT_STATES.name]]
        # every step, in order (a state sent again while the graph started is a copy)
        assert sorted(set(stamps)) == [k * STEP_NS for k in range(steps + 1)], name
        assert stamps == sorted(stamps), name
        commands = {contract.stamp_to_ns(m.header.stamp)
                    for _, m in topics[contract.COMMAND.name]}
        assert len(commands) == steps, name
        # The bag names the effective scenario of the run (the file with --duration applied).
        custom = bag.bag_custom_data(path)
        recorded = yaml.safe_load(custom['scenario_yaml'])
        original = yaml.safe_load((REPO / 'scenarios' / scenario).read_text())
        assert recorded.pop('duration') == duration, name
        original.pop('duration', None)
        recorded['plant'] = dict(recorded['plant'])
        assert recorded == original, name
        assert custom['scenario_yaml'].splitlines()[0].endswith(f'{scenario} --duration '
                                                                f'{duration:g}'), name


# --- (b) namespaces ------------------------------------------------------------------------

STEPS = 400
START, RATE = 0.08, 0.05
WALL_POSITION = 0.082
STIFFNESS = {'/a': 50.0, '/b': 400.0}


def desired(t_ns):
    return START + RATE * t_ns * 1e-9, RATE, 0.0


def reference_tips(stiffness):
    """Tip positions of the same loop on the cores, without ROS."""
    plant = FlexiblePlant(ModalModel(n_modes=4), WallParameters.defaults(
        position=WALL_POSITION, stiffness=stiffness, damping=0.0, enabled=True), 1e-3)
    plant.reset(START)
    core = ControllerCore({spec.name: spec.default for spec in CONTROLLER_NODE_SPECS})
    tips, forces = [], []
    for _ in range(STEPS):
        sample = plant.sample()
        tips.append(sample.x)
        forces.append(sample.force)
        plant.step(core.compute(sample.x, sample.x_dot, sample.q, sample.q_dot, sample.force,
                                *desired(sample.t_ns)))
    return np.array(tips), np.array(forces)


class Driver:
    """The scenario of one namespace: answers every state there with desired_tip."""

    def __init__(self, graph, namespace):
        self.node = Node('driver', namespace=namespace, context=graph.context)
        graph.executor.add_node(self.node)
        qos = qos_profile()
        self.publisher = self.node.create_publisher(contract.DESIRED_TIP.python_class,
                                                    contract.DESIRED_TIP.name, qos)
        self.tip, self.force, self.clock = {}, {}, []
        self.node.create_subscription(contract.CONTACT_WRENCH.python_class,
                                      contract.CONTACT_WRENCH.name, self._on_state, qos)
        self.node.create_subscription(contract.TIP_STATE.python_class,
                                      contract.TIP_STATE.name, self._on_tip, qos)
        # relative: /a/clock for the driver of /a
        self.node.create_subscription(contract.CLOCK.python_class, 'clock',
                                      lambda msg: self.clock.append(
                                          contract.stamp_to_ns(msg.clock)), qos)

    def _on_state(self, msg):
        t_ns, force = contract.read_contact_wrench(msg)
        self.force.setdefault(t_ns, []).append(force)
        if t_ns < STEPS * STEP_NS:
            self.publisher.publish(contract.build_desired_tip(t_ns, *desired(t_ns)))

    def _on_tip(self, msg):
        t_ns, x, _ = contract.read_tip_state(msg)
        self.tip.setdefault(t_ns, []).append(x)


@pytest.fixture
def graph():
    graph = RosGraph('namespace_tester')
    yield graph
    for node in list(graph.executor.get_nodes()):
        if node is not graph.node:
            graph.executor.remove_node(node)
            node.destroy_node()
    graph.close()


def test_two_namespaces_in_one_domain_do_not_mix(graph):
    absolute_clock = []
    graph.node.create_subscription(contract.CLOCK.python_class, '/clock',
                                   lambda msg: absolute_clock.append(
                                       contract.stamp_to_ns(msg.clock)), qos_profile())
    drivers = {ns: Driver(graph, ns) for ns in STIFFNESS}
    for ns, stiffness in STIFFNESS.items():
        graph.start('plant_node', '-r', f'__ns:={ns}', '-p',
                    f'wall.position:={WALL_POSITION}', '-p', f'wall.stiffness:={stiffness}',
                    '-p', 'lockstep.start_delay:=0.2')
        graph.start('controller_node', '-r', f'__ns:={ns}')
    last = (STEPS - 1) * STEP_NS
    assert graph.spin_until(lambda: all(last in d.tip for d in drivers.values()), 180)
    graph.spin_until(lambda: False, 0.5)  # anything stray would arrive now

    for ns, driver in drivers.items():
        expected_tips, expected_forces = reference_tips(STIFFNESS[ns])
        stamps = [k * STEP_NS for k in range(STEPS)]
        # One value per stamp (re-sends repeat it) and it is this namespace's loop, exactly.
        assert all(len(set(driver.tip[t])) == 1 for t in stamps), ns
        tips = np.array([driver.tip[t][0] for t in stamps])
        forces = np.array([driver.force[t][0] for t in stamps])
        np.testing.assert_allclose(tips, expected_tips, rtol=0, atol=1e-12, err_msg=ns)
        np.testing.assert_allclose(forces, expected_forces, rtol=0, atol=1e-9, err_msg=ns)
    # The two walls really differ: the runs are distinguishable, so mixing would show.
    assert np.max(np.abs(reference_tips(STIFFNESS['/a'])[1]
                         - reference_tips(STIFFNESS['/b'])[1])) > 1e-3

    # The clock is relative: each plant publishes the clock of its own namespace and no plant
    # publishes the absolute /clock (the drivers subscribe to their relative 'clock').
    count = graph.node.count_publishers
    assert count('/a/clock') == 1 and count('/b/clock') == 1 and count('/clock') == 0
    assert not absolute_clock
    for ns, driver in drivers.items():
        assert driver.clock and max(driver.clock) >= last, ns
        assert set(driver.clock) <= set(driver.tip), ns
