"""Faults on the command path of a running plant, and a missing controller.

Lockstep: NaN, infinite and too large commands are refused, counted, the first logged with its
value, the last valid command held and every refusal reported on ``plant_faults``; stale,
duplicate and future stamps are refused without a step. The plant never integrates a NaN: its
states equal a reference core stepped with the held commands. With no controller the lockstep
plant waits (no new stamp), sends its state again and warns once; a realtime plant steps on
``realtime.fallback`` and counts the late steps.
"""

import math
import time

import numpy as np
import pytest

from flexlink_msgs_py import contract
from flexlink_plant.model import ModalModel
from flexlink_plant.plant import FlexiblePlant
from flexlink_plant.contact import WallParameters

from support.lockstep_driver import ControllerStandIn


STEP_NS = 1_000_000
STEPS = 30
NAN_AT, INF_AT, LIMIT_AT, STALE_AT, FUTURE_AT, DUPLICATE_AT, NAN2_AT = 5, 8, 11, 14, 17, 20, 23
REFUSED_VALUE = {NAN_AT: math.nan, INF_AT: math.inf, LIMIT_AT: 2e4, NAN2_AT: math.nan}


def good_command(k):
    return 3.0 * math.cos(0.3 * k)


def scripted_commands(k, t_ns):
    """The commands answering the state of step k: good ones, and the faults of the test."""
    if k in REFUSED_VALUE:
        return [(t_ns, REFUSED_VALUE[k])]
    sent = []
    if k == STALE_AT:
        sent.append((t_ns - 3 * STEP_NS, 1.0))  # out of order
    if k == FUTURE_AT:
        sent.append((t_ns + STEP_NS, 1.0))  # no state with that stamp yet
    sent.append((t_ns, good_command(k)))
    if k == DUPLICATE_AT:
        sent.append((t_ns, -1.0))  # a second command for a step already taken
    return sent


def Driver(graph, answer=True):
    """The test as the plant's controller, answering with :func:`scripted_commands`."""
    return ControllerStandIn(graph, scripted_commands, limit=STEPS, answer=answer)


def fault_counts(faults):
    counts = {}
    for event in faults:
        counts[event['name']] = max(counts.get(event['name'], 0), int(event['count']))
    return counts


def test_bad_commands_refused_counted_held_never_integrated(graph, tmp_path):
    log = tmp_path / 'plant.log'
    graph.start('plant_node', '-p', 'lockstep.start_delay:=0.2', log=log)
    driver = Driver(graph)
    last = STEPS * STEP_NS
    topics = ('joint_states', 'modal_states', 'tip_state', 'contact_wrench')
    assert graph.spin_until(lambda: all(last in driver.first_by_stamp(name) for name in topics)
                            and fault_counts(driver.faults).get('stale_command', 0) >= 1
                            and fault_counts(driver.faults).get('duplicate_command', 0) >= 1,
                            120)
    graph.close()  # stops the plant: its log is complete

    # Counted and reported on plant_faults, by kind.
    counts = fault_counts(driver.faults)
    assert counts.get('non_finite_command') == 3  # NaN, inf, NaN
    assert counts.get('command_limit') == 1
    assert counts.get('stale_command') == 1  # out of order
    assert counts.get('duplicate_command') == 1  # a second command for a stamp taken
    assert counts.get('future_command') == 1
    assert all(e['level'] >= 1 and e['message'] for e in driver.faults)

    # The first of each kind is logged with its value; further ones only counted.
    text = log.read_text(errors='replace')
    assert text.count('not finite') == 1 and 'command nan' in text
    assert text.count('command.max_abs') == 1 and '20000.0' in text

    # Exactly one state per stamp 0..STEPS, and the states are the reference's, stepped
    # with the held command where one was refused: no NaN ever reached the integrator.
    reference = FlexiblePlant(ModalModel(n_modes=4), WallParameters.defaults(), 1e-3)
    reference.reset(0.08)
    held = 0.0
    joint = driver.first_by_stamp('joint_states')
    modal = driver.first_by_stamp('modal_states')
    tip = driver.first_by_stamp('tip_state')
    assert sorted(joint) == [k * STEP_NS for k in range(STEPS + 1)]
    for k in range(STEPS + 1):
        sample = reference.sample()
        t_ns = k * STEP_NS
        _, theta, theta_dot, _ = contract.read_joint_states(joint[t_ns])
        _, q, q_dot = contract.read_modal_states(modal[t_ns])
        _, x, x_dot = contract.read_tip_state(tip[t_ns])
        assert all(math.isfinite(v) for v in (theta, theta_dot, x, x_dot, *q, *q_dot))
        assert (theta, theta_dot, x, x_dot) == (sample.theta, sample.theta_dot, sample.x,
                                                sample.x_dot), k
        np.testing.assert_array_equal(q, sample.q)
        np.testing.assert_array_equal(q_dot, sample.q_dot)
        if k < STEPS:
            if k not in REFUSED_VALUE:
                held = good_command(k)
            reference.step(held)


def test_lockstep_without_controller_waits_and_warns_once(graph, tmp_path):
    log = tmp_path / 'plant.log'
    graph.start('plant_node', '-p', 'lockstep.start_delay:=0.1', '-p',
                'lockstep.warn_timeout:=0.5', '-p', 'lockstep.resend_period:=0.2', log=log)
    driver = Driver(graph, answer=False)  # a command publisher exists, but never speaks
    # The state is sent again and again (every resend_period), well past the warning.
    assert graph.spin_until(lambda: len(driver.messages['contact_wrench']) >= 12, 120)
    graph.close()
    stamps = {contract.stamp_to_ns(m.header.stamp) for name in driver.messages
              for m in driver.messages[name]}
    assert stamps == {0}, 'the plant stepped without a command'
    text = log.read_text(errors='replace')
    assert text.count('no command for the state at t = 0.000000 s') == 1, text
    assert 'waiting (no step is taken without a command)' in text


@pytest.mark.parametrize('fallback', ['hold', 'zero'])
def test_realtime_without_controller_applies_fallback_and_counts(graph, tmp_path, fallback):
    step = 0.01
    log = tmp_path / 'plant.log'
    graph.start('plant_node', '-p', 'plant.clock:=realtime', '-p', f'plant.step:={step}',
                '-p', f'control.period:={step}', '-p', f'realtime.fallback:={fallback}',
                '-p', 'wall.enabled:=false', log=log)
    driver = Driver(graph, answer=False)
    u = 4.0
    sent = []

    def send_once():
        # One valid command, stamped with a state the plant has already left: it is late,
        # and becomes the command a 'hold' fallback holds.
        if not sent and driver.messages['joint_states']:
            stamp = contract.stamp_to_ns(driver.messages['joint_states'][0].header.stamp)
            driver.publisher.publish(contract.build_command(stamp, u))
            sent.append(stamp)
        return sent and len(driver.messages['joint_states']) >= 250
    assert graph.spin_until(send_once, 120)
    assert graph.spin_until(lambda: fault_counts(driver.faults).get('late_command', 0) > 100,
                            60)
    graph.close()
    counts = fault_counts(driver.faults)
    assert counts['late_command'] > 100
    assert 'late; applying realtime.fallback = ' + fallback in log.read_text(errors='replace')
    # The last steps: with 'hold' the hub keeps accelerating at u, with 'zero' it coasts.
    joint = [contract.read_joint_states(m) for m in driver.messages['joint_states'][-20:]]
    stamps = [j[0] for j in joint]
    assert stamps == sorted(set(stamps)) and stamps[-1] > stamps[0]
    theta_dot = np.array([j[2] for j in joint])
    expected = u * step if fallback == 'hold' else 0.0
    np.testing.assert_allclose(np.diff(theta_dot), expected, rtol=1e-9, atol=1e-12)


def test_realtime_plant_that_cannot_hold_its_step_says_so_and_stops(graph, tmp_path):
    """A 10 us realtime step no Python timer holds: measured over the first ticks, the plant
    says so (error, and a level-2 realtime_budget status naming the figures) and stops
    rather than running in slow motion."""
    step = 1e-5
    log = tmp_path / 'plant.log'
    # No start on the fallback: the clock starts on the test's command, once the test's
    # subscriptions are matched (they got the initial state).
    graph.start('plant_node', '-p', 'plant.clock:=realtime', '-p', f'plant.step:={step}',
                '-p', f'control.period:={step}', '-p', 'wall.enabled:=false',
                '-p', 'lockstep.warn_timeout:=60.0', log=log)
    driver = Driver(graph, answer=False)
    sent = []

    def close_the_loop():
        # One command for the initial state: the realtime clock starts (a loop is closed).
        if not sent and driver.messages['joint_states']:
            sent.append(driver.publisher.publish(contract.build_command(0, 0.0)))
        return any(f['name'] == 'realtime_budget' for f in driver.faults)
    assert graph.spin_until(close_the_loop, 120)
    budget, = [f for f in driver.faults if f['name'] == 'realtime_budget']
    assert budget['level'] == 2
    assert float(budget['realtime_factor']) < 0.95
    # The plant stopped: its last states are no longer followed by new ones. First the
    # states already sent are taken (on a loaded machine the test's executor may still be
    # behind them a second after the fault): until none came for a second.
    seen = [len(driver.messages['joint_states']), time.monotonic()]

    def quiet_for_a_second():
        if len(driver.messages['joint_states']) != seen[0]:
            seen[:] = [len(driver.messages['joint_states']), time.monotonic()]
        return time.monotonic() - seen[1] >= 1.0
    assert graph.spin_until(quiet_for_a_second, 60)
    count = len(driver.messages['joint_states'])
    graph.spin_until(lambda: False, 1.0)
    assert len(driver.messages['joint_states']) == count
    graph.close()
    text = log.read_text(errors='replace')
    assert 'realtime cannot hold plant.step on this machine now' in text, text
    assert 'the plant stops' in text
