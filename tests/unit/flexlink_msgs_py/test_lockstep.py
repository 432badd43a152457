"""The lockstep protocol's ROS-free core, without a graph: gate, assembler, responder, flow
window, and the judgement of a realtime timer.

The nodes run these classes on their messages; here they get the orders a transport may
produce (interleaved stamps, repeats, a lost message, a re-sent state).
"""

import numpy as np
import pytest

from flexlink_msgs_py.lockstep import (
    CommandFault, CommandGate, FlowWindow, GateMode, judge_timer, Reply, Responder, StepAssembler,
    STOP_LEVEL)

INPUTS = ('modal_states', 'tip_state', 'contact_wrench', 'desired_tip')


def test_a_step_is_complete_with_its_last_input_in_any_order():
    steps = StepAssembler(INPUTS)
    for name in ('desired_tip', 'contact_wrench', 'modal_states'):
        assert steps.add(0, name, name.upper()) is None
    assert steps.missing(0) == ('tip_state',)
    entry = steps.add(0, 'tip_state', 'T')
    assert entry == {'desired_tip': 'DESIRED_TIP', 'contact_wrench': 'CONTACT_WRENCH',
                     'modal_states': 'MODAL_STATES', 'tip_state': 'T'}
    assert steps.done_ns == 0 and not steps.waiting


def test_interleaved_stamps_are_kept_apart():
    # The pipelined scenario sends desired_tip of step k + 1 before the state of k + 1.
    steps = StepAssembler(INPUTS)
    steps.add(1000, 'desired_tip', 'd1')
    for name in INPUTS[:3]:
        steps.add(0, name, f'{name}0')
    entry = steps.add(0, 'desired_tip', 'd0')
    assert entry['desired_tip'] == 'd0'
    assert steps.oldest()[0] == 1000 and steps.missing(1000) == INPUTS[:3]


def test_inputs_of_a_completed_or_older_stamp_are_refused():
    steps = StepAssembler(INPUTS)
    for name in INPUTS:
        steps.add(1000, name, 1)
    assert steps.add(1000, 'tip_state', 2) is None  # a repeat: answered already
    assert steps.add(0, 'tip_state', 2) is None  # older
    assert not steps.waiting


def test_completing_a_stamp_drops_older_incomplete_ones():
    steps = StepAssembler(INPUTS)
    steps.add(0, 'tip_state', 'lost step')
    for name in INPUTS:
        entry = steps.add(1000, name, name)
    assert entry is not None and steps.oldest() is None


def test_missing_and_overtaken_name_the_stale_inputs():
    steps = StepAssembler(INPUTS)
    steps.add(0, 'modal_states', 0, now=5.0)
    steps.add(0, 'tip_state', 0)
    steps.add(1000, 'desired_tip', 1)
    assert steps.oldest() == (0, 5.0)
    assert steps.missing(0) == ('contact_wrench', 'desired_tip')
    assert steps.overtaken(0) == ('desired_tip',)


def test_assembler_rejects_unknown_or_repeated_names():
    with pytest.raises(ValueError):
        StepAssembler(('a', 'a'))
    with pytest.raises(KeyError, match='not one of'):
        StepAssembler(INPUTS).add(0, 'joint_states', 0)


def test_reset_lets_stamps_be_taken_again():
    steps = StepAssembler(('a',))
    assert steps.add(5, 'a', 1) == {'a': 1}
    steps.reset()
    assert steps.add(5, 'a', 2) == {'a': 2}


def test_responder_answers_once_and_resends_the_same_answer():
    responder = Responder()
    assert responder.classify(0) is Reply.NEW
    responder.record(0, 'u0')
    assert responder.classify(0) is Reply.RESEND and responder.resend(0) == 'u0'
    assert responder.classify(1000) is Reply.NEW
    responder.record(1000, 'u1')
    assert responder.classify(0) is Reply.STALE and responder.resend(0) is None
    assert responder.resend(1000) == 'u1'


def test_responder_with_no_message_for_a_stamp_resends_nothing():
    responder = Responder()
    responder.record(0, None)  # answered, but nothing to publish (no control instant)
    assert responder.classify(0) is Reply.RESEND and responder.resend(0) is None
    responder.reset()
    assert responder.classify(0) is Reply.NEW


def test_flow_window_holds_the_plant_within_the_window():
    window = FlowWindow(3, 1000)
    assert window.enabled and not window.ready and not window.allows(1000)
    window.progress(0)
    assert window.ready
    assert window.allows(3000) and not window.allows(4000)
    window.progress(2000)
    window.progress(1000)  # reports may come out of order: the newest counts
    assert window.recorded_ns == 2000 and window.allows(5000) and not window.allows(6000)
    assert window.recorded(2000) and not window.recorded(2001)


def test_flow_window_zero_never_waits():
    window = FlowWindow(0, 1000)
    assert window.ready and window.allows(10 ** 12) and window.recorded(10 ** 12)


@pytest.mark.parametrize('steps, step_ns', [(-1, 1000), (1.5, 1000), (True, 1000), (2, 0)])
def test_flow_window_refuses_bad_values(steps, step_ns):
    with pytest.raises(ValueError, match='refused'):
        FlowWindow(steps, step_ns)


MS = 1_000_000


@pytest.mark.parametrize('mode', list(GateMode))
def test_a_controller_with_another_delay_is_refused_by_its_first_command(mode):
    # Plant 0, controller 1: the first answer is stamped one period ahead of its state.
    plant = CommandGate(100.0, mode, 0.0, lead_ns=0, period_ns=MS)
    plant.open(0)
    verdict = plant.offer(MS, 1.0)
    assert verdict.fault is CommandFault.DELAY_MISMATCH and verdict.fault.stops
    assert verdict.value is None  # no step on it
    assert 'control.delay_steps = 1' in verdict.message and 'the plant stops' in verdict.message
    # Plant 1, controller 0: the first answer carries the stamp of the plant's first state.
    delayed = CommandGate(100.0, mode, 0.0, lead_ns=MS, period_ns=MS)
    delayed.open(0)
    delayed.open(MS)  # the first instant is stepped on the held command
    verdict = delayed.offer(0, 1.0)
    assert verdict.fault is CommandFault.DELAY_MISMATCH and verdict.value is None
    assert 'control.delay_steps = 0' in verdict.message
    assert STOP_LEVEL == 2 and not CommandFault.FUTURE.stops


def test_matching_delays_and_later_stray_stamps_are_no_mismatch():
    delayed = CommandGate(100.0, GateMode.LOCKSTEP, 0.0, lead_ns=MS, period_ns=MS)
    delayed.open(0)
    assert delayed.offer(MS, 1.0).value == 1.0  # the delayed controller's first answer
    plain = CommandGate(100.0, GateMode.LOCKSTEP, 0.0, period_ns=MS)
    plain.open(0)
    assert plain.offer(0, 1.0).value == 1.0
    plain.open(MS)
    assert plain.offer(2 * MS, 1.0).fault is CommandFault.FUTURE  # one stray command
    # After a reset an answer to the old state may carry the new first stamp: not a mismatch.
    delayed.reset()
    delayed.open(5 * MS)
    assert delayed.offer(5 * MS, 2.0).fault is not CommandFault.DELAY_MISMATCH


def test_each_refused_command_is_counted_once_by_its_first_reason():
    # 10,000 NaN commands at one stamp: the first is refused for its value (the held
    # command applies), every other one as a second command for a stamp already taken.
    gate = CommandGate(100.0, GateMode.LOCKSTEP, 0.0, period_ns=MS)
    gate.open(0)
    counts = {}
    for _ in range(10_000):
        fault = gate.offer(0, float('nan')).fault
        counts[fault] = counts.get(fault, 0) + 1
        gate.open(MS)  # the plant stepped on the held command after the first
    assert counts == {CommandFault.NON_FINITE: 1, CommandFault.DUPLICATE: 9_999}
    assert gate.offer(MS - 1, 1.0).fault is CommandFault.STALE


STEP_S = 1e-3  # a 1 ms plant step [s]


def _ticks(intervals):
    return np.concatenate([[10.0], 10.0 + np.cumsum(intervals)])


def test_a_timer_on_time_holds_the_step():
    verdict = judge_timer(_ticks([STEP_S] * 400), STEP_S)
    assert verdict.holds and not verdict.slow
    assert verdict.p50_s == pytest.approx(STEP_S) and verdict.factor == pytest.approx(1.0)


def test_a_timer_three_percent_slow_is_slow_motion():
    verdict = judge_timer(_ticks([1.03 * STEP_S] * 400), STEP_S)
    assert verdict.slow and not verdict.holds
    assert verdict.factor == pytest.approx(1 / 1.03)


def test_lost_ticks_are_slow_motion_though_the_median_is_on_time():
    # every 10th tick comes a period late and the timer skips the period it missed
    verdict = judge_timer(_ticks(([STEP_S] * 9 + [2 * STEP_S]) * 40), STEP_S)
    assert verdict.p50_s == pytest.approx(STEP_S)
    assert verdict.factor == pytest.approx(10 / 11)
    assert verdict.slow and not verdict.holds


def test_one_stall_is_a_tail_not_slow_motion():
    # 500 ticks on time but one 5 ms stall (four ticks lost): factor 0.99
    verdict = judge_timer(_ticks([STEP_S] * 250 + [5 * STEP_S] + [STEP_S] * 249), STEP_S)
    assert verdict.factor == pytest.approx(500 / 504)
    assert not verdict.slow


def test_late_ticks_caught_up_keep_the_clock_but_not_the_tail():
    # a tick 3 ms late, then the two it owed at once (the executor's queued events)
    verdict = judge_timer(_ticks(([STEP_S] * 47 + [3 * STEP_S, 0.0, 0.0]) * 8), STEP_S)
    assert verdict.factor == pytest.approx(1.0) and verdict.p50_s == pytest.approx(STEP_S)
    assert verdict.p99_s == pytest.approx(3 * STEP_S)
    assert not verdict.slow and not verdict.holds


def test_judge_timer_refuses_too_few_ticks():
    with pytest.raises(ValueError, match='at least two'):
        judge_timer([1.0], STEP_S)
