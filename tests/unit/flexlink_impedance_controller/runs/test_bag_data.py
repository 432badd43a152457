"""flexlink_impedance_controller.runs.bag_data: a recorded bag read back as RunData and tables."""

import numpy as np
import pytest

from support.bags import record_bag

pytest.importorskip('rclpy')


from flexlink_impedance_controller.runs.bag_data import (  # noqa: E402
    run_from_bag, _step_gaps, topic_tables)
from flexlink_msgs_py import contract  # noqa: E402
from flexlink_msgs_py.bag import io as bag  # noqa: E402

STEP_NS = 1_000_000


def test_a_bag_reads_back_on_the_step_grid(tmp_path):
    run = run_from_bag(record_bag(tmp_path / 'run', 10, resend=(3,)))
    np.testing.assert_array_equal(run.t, np.arange(10) * 1e-3)  # the re-sent state once
    np.testing.assert_array_equal(run.theta, 0.1 * np.arange(10))
    np.testing.assert_array_equal(run.tau, 2.0 * np.arange(10))
    np.testing.assert_array_equal(run.q[:, 0], 0.01 * np.arange(10))
    np.testing.assert_array_equal(run.q_dot[:, 1], -0.01 * np.arange(10))
    np.testing.assert_array_equal(run.x, 0.5 * np.arange(10))
    np.testing.assert_array_equal(run.u, -1.0 * np.arange(10))
    np.testing.assert_array_equal(run.eta, np.arange(10.0))
    assert run.n_modes == 2 and run.force[6] == 3.0 and run.force[5] == 0.0
    assert run.events == [{'time_s': 0.006, 'what': 'contact', 'accepted': True,
                           'reason': 'force'}]
    assert run.metadata['scenario'] == {'name': 'tiny', 'duration': 0.009}
    assert run.metadata['gaps'] == []
    assert run.metadata['counts'][contract.JOINT_STATES.name] == 11


def test_missing_steps_are_named_as_gaps(tmp_path):
    run = run_from_bag(record_bag(tmp_path / 'run', 10, skip=(4, 5)))
    assert run.t.size == 8
    assert run.metadata['gaps'] == [(0.003, 0.006)]


def test_a_bag_missing_only_its_last_step_names_the_gap(tmp_path):
    # The run lasted 10 ms (its last state is stamped 10 ms); the bag ends at 9 ms.
    run = run_from_bag(record_bag(tmp_path / 'run', 10, scenario='name: tiny\nduration: 0.01\n'))
    assert run.metadata['gaps'] == [(0.009, 0.01)]
    complete = run_from_bag(record_bag(tmp_path / 'full', 11,
                                       scenario='name: tiny\nduration: 0.01\n'))
    assert complete.metadata['gaps'] == []


def test_step_gaps():
    assert _step_gaps([]) == []
    assert _step_gaps([0, 10, 20, 40, 50]) == [(20e-9, 40e-9)]
    assert _step_gaps([10, 20, 30]) == [(0.0, 10e-9)]


def test_a_bag_without_two_complete_steps_is_refused(tmp_path):
    with pytest.raises(bag.BagError, match='1 complete plant steps'):
        run_from_bag(record_bag(tmp_path / 'run', 1))


def test_topic_tables_hold_every_topic_by_column(tmp_path):
    tables = topic_tables(record_bag(tmp_path / 'run', 4))
    assert set(tables) >= {contract.JOINT_STATES.name, contract.MODAL_STATES.name,
                           contract.CONTROLLER_STATE.name, contract.DESIRED_TIP.name}
    joint = tables[contract.JOINT_STATES.name]
    assert list(joint) == ['log_time [ns]', 'stamp [ns]', 'theta [rad]', 'theta_dot [rad/s]',
                           'tau [N m]']
    # Times as integer nanoseconds: the stamps and the log times exactly.
    assert joint['stamp [ns]'].dtype == np.int64
    np.testing.assert_array_equal(joint['stamp [ns]'], np.arange(4) * STEP_NS)
    np.testing.assert_array_equal(joint['log_time [ns]'], 10 + 70 * np.arange(4))
    np.testing.assert_array_equal(joint['theta [rad]'], 0.1 * np.arange(4))
    assert tables[contract.MODAL_STATES.name]['q [m kg^0.5]'].shape == (4, 2)
    np.testing.assert_array_equal(tables[contract.CONTROLLER_STATE.name]['u [rad/s^2]'],
                                  np.arange(4.0))
    assert list(tables[contract.DESIRED_TIP.name])[2:] == ['x_d [m]', 'x_d_dot [m/s]',
                                                           'x_d_ddot [m/s^2]']
