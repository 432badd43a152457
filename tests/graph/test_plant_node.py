"""The plant node driven in lockstep by the test, with no launch system."""

import numpy as np
import pytest

from flexlink_msgs_py import contract
from flexlink_plant.model import ModalModel
from flexlink_plant.plant import FlexiblePlant
from flexlink_plant.contact import WallParameters

from support.lockstep_driver import ControllerStandIn


STEPS = 60
COMMAND = 2.0  # rad/s^2, pushes the tip towards the wall


def recorder_for(graph, command):
    """The test as the plant's controller: ``command`` for each of the first STEPS states."""
    return ControllerStandIn(graph, lambda k, t_ns: [(t_ns, command)], limit=STEPS,
                             topics=(*contract.STATE_TOPICS, contract.CLOCK,
                                     contract.BEAM_MARKER, contract.PLANT_FAULTS))


def test_lockstep_contract_parameters_and_wall(graph):
    graph.start('plant_node', '-p', 'wall.position:=0.0799', '-p', 'wall.stiffness:=1000.0')
    recorder = recorder_for(graph, COMMAND)
    assert graph.spin_until(lambda: all(len(recorder.messages[t.name]) >= STEPS + 1
                                        for t in (*contract.STATE_TOPICS, contract.CLOCK)),
                            120)

    # Every state topic of one step carries the same stamp, one message per step, in order.
    stamps = {}
    for topic in contract.STATE_TOPICS:
        stamps[topic.name] = [contract.stamp_to_ns(m.header.stamp)
                              for m in recorder.messages[topic.name]][:STEPS + 1]
    expected = [k * 1_000_000 for k in range(STEPS + 1)]
    for name, values in stamps.items():
        assert values == expected, name
    clock = [contract.stamp_to_ns(m.clock)
             for m in recorder.messages[contract.CLOCK.name]][:STEPS + 1]
    assert clock == expected, sorted(set(expected) - set(clock))

    # Contents follow the contract and agree with the core stepped by the same commands.
    model = ModalModel(n_modes=4)
    reference = FlexiblePlant(
        model, WallParameters.defaults(position=0.0799, stiffness=1000.0), 1e-3)
    reference.reset(0.08)
    for k in range(STEPS + 1):
        sample = reference.sample()
        t_ns, theta, theta_dot, tau = contract.read_joint_states(
            recorder.messages['joint_states'][k])
        _, q, q_dot = contract.read_modal_states(recorder.messages['modal_states'][k])
        _, x, x_dot = contract.read_tip_state(recorder.messages['tip_state'][k])
        _, force = contract.read_contact_wrench(recorder.messages['contact_wrench'][k])
        assert theta == sample.theta and theta_dot == sample.theta_dot
        assert tau == pytest.approx(sample.tau, rel=1e-12, abs=1e-15)
        np.testing.assert_array_equal(q, sample.q)
        np.testing.assert_array_equal(q_dot, sample.q_dot)
        assert (x, x_dot, force) == (sample.x, sample.x_dot, sample.force)
        reference.step(COMMAND)
    forces = [contract.read_contact_wrench(m)[1] for m in recorder.messages['contact_wrench']]
    assert max(forces) > 0.0, 'the tip should have start pressed into the wall at 0.0799 m'
    assert min(forces) >= 0.0
    assert recorder.messages['beam_marker'], 'no beam_marker published'
    link = recorder.messages['beam_marker'][0].markers[0]
    assert len(link.points) > 2

    # A bad value is refused with a reason naming the value and the rule; the old one stays.
    result, = graph.set_parameters('flexlink_plant', {'wall.stiffness': -5.0})
    assert not result.successful
    assert 'wall.stiffness' in result.reason and '-5.0' in result.reason
    result, = graph.set_parameters('flexlink_plant', {'wall.damping': float('nan')})
    assert not result.successful and 'wall.damping' in result.reason and 'nan' in result.reason
    result, = graph.set_parameters('flexlink_plant', {'plant.modes': 3})
    assert not result.successful  # read-only
    values = graph.get_parameters('flexlink_plant', ['wall.stiffness'])
    assert values['wall.stiffness'] == 1000.0

    # A wall change takes effect at the next step: disable the wall, force drops to zero.
    result, = graph.set_parameters('flexlink_plant', {'wall.enabled': False})
    assert result.successful, result.reason
    recorder.limit = STEPS + 20
    start = len(recorder.messages['contact_wrench'])
    graph.spin_until(lambda: len(recorder.messages['contact_wrench']) >= STEPS + 21, 60)
    later = [contract.read_contact_wrench(m)[1]
             for m in recorder.messages['contact_wrench'][start + 1:]]
    assert later and all(f == 0.0 for f in later)
