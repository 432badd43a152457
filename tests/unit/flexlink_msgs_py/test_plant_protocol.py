"""The plant's protocol objects without ROS (flexlink_msgs_py.plant_protocol).

Each test drives one object with plain values, as the plant node or the reference engine does,
and checks an analytic sequence: the commands a delay-1 run applies, the late steps and the
fallback of a realtime run, the times the plant may start, the times a waiting plant resends.
"""

import pytest

from flexlink_msgs_py.lockstep import SamplingGrid
from flexlink_msgs_py.plant_protocol import (
    BudgetOutcome, DelayQueue, LATE_REPORT_EVERY, RealtimeSteps, ResendWatchdog, StartGate,
    StartState, Taken, TakenSource)

MS = 1_000_000  # ns

#: plant.step 1 ms, control.period 2 ms: control instants at even milliseconds.
GRID = SamplingGrid(1 * MS, 2 * MS)


# --- DelayQueue --------------------------------------------------------------------------------

def _engine_run(delay, commands, held=0.0):
    """The reference engine's pattern: at instant k compute u_k, queue it for its instant, take
    what applies now. Returns the commands applied at the instants."""
    queue = DelayQueue(GRID, delay, 0)
    applied = []
    for k, u in enumerate(commands):
        t_ns = k * GRID.period_ns
        queue.push(t_ns + queue.lead_ns, u)
        applied.append(queue.take(t_ns).command(held))
    return applied


def test_delay_one_applies_the_previous_instants_command_and_the_held_one_first():
    assert _engine_run(1, [1.0, 2.0, 3.0, 4.0], held=0.5) == [0.5, 1.0, 2.0, 3.0]


def test_delay_zero_applies_each_command_at_its_own_instant():
    assert _engine_run(0, [1.0, 2.0, 3.0, 4.0], held=0.5) == [1.0, 2.0, 3.0, 4.0]


def test_lead_is_delay_steps_control_periods():
    assert DelayQueue(GRID, 0, 0).lead_ns == 0
    assert DelayQueue(GRID, 1, 0).lead_ns == 2 * MS


@pytest.mark.parametrize('delay', [2, -1, True, 0.5])
def test_delay_steps_other_than_zero_or_one_refused(delay):
    with pytest.raises(ValueError, match='control.delay_steps'):
        DelayQueue(GRID, delay, 0)


def test_first_instant_only_with_a_delay():
    assert DelayQueue(GRID, 1, 4 * MS).take(4 * MS) == Taken(TakenSource.FIRST)
    assert DelayQueue(GRID, 0, 4 * MS).take(4 * MS) == Taken(TakenSource.MISSING)
    assert DelayQueue(GRID, 1, 4 * MS).take(6 * MS) == Taken(TakenSource.MISSING)


def test_early_command_is_kept_until_its_instant_and_taken_once():
    queue = DelayQueue(GRID, 1, 0)
    queue.push(2 * MS, 7.0)  # came before the state of 2 ms was published
    assert len(queue) == 1
    assert queue.take(2 * MS) == Taken(TakenSource.QUEUED, 7.0)
    assert len(queue) == 0
    assert queue.take(2 * MS).source is TakenSource.MISSING


def test_a_command_stamped_before_the_instant_is_never_applied():
    queue = DelayQueue(GRID, 0, 0)
    queue.push(2 * MS, 1.0)
    queue.push(4 * MS, 2.0)
    assert queue.take(4 * MS).value == 2.0
    assert len(queue) == 0  # the one of 2 ms was dropped
    queue.push(6 * MS, 3.0)
    queue.push(8 * MS, 4.0)
    queue.discard_before(8 * MS)
    assert queue.take(6 * MS).source is TakenSource.MISSING
    assert queue.take(8 * MS).value == 4.0


def test_taken_command():
    assert Taken(TakenSource.QUEUED, 2.0).command(9.0) == 2.0
    assert Taken(TakenSource.FIRST).command(9.0) == 9.0
    assert Taken(TakenSource.MISSING).command(9.0) is None


def test_resend_first_is_the_previous_control_instants_state_with_a_delay():
    queue = DelayQueue(GRID, 1, 0)
    assert queue.resend_first is None
    queue.published(0, 's0')
    assert queue.resend_first is None  # one instant published: none before it
    queue.published(1 * MS, 's1')  # between instants: not kept
    queue.published(2 * MS, 's2')
    assert queue.resend_first == 's0'
    queue.published(3 * MS, 's3')
    queue.published(4 * MS, 's4')
    assert queue.resend_first == 's2'
    without = DelayQueue(GRID, 0, 0)
    without.published(0, 's0')
    without.published(2 * MS, 's2')
    assert without.resend_first is None


def test_reset_forgets_commands_and_states_and_moves_the_first_instant():
    queue = DelayQueue(GRID, 1, 0)
    queue.published(0, 's0')
    queue.published(2 * MS, 's2')
    queue.push(4 * MS, 1.0)
    queue.reset(6 * MS)
    assert len(queue) == 0 and queue.resend_first is None
    assert queue.take(6 * MS).source is TakenSource.FIRST
    assert queue.take(0).source is TakenSource.MISSING


# --- RealtimeSteps -----------------------------------------------------------------------------

def _realtime_run(hold_on_late, delay, arrivals, steps, initial=0.0):
    """Step a realtime plant through ``steps`` steps; ``arrivals`` maps a step's time [ns] to the
    (stamp, u) commands that came before it (as the gate passed them). Returns the commands
    applied, the late flags and the policy."""
    queue = DelayQueue(GRID, delay, 0)
    policy = RealtimeSteps(queue, hold_on_late)
    applied_u, held = initial, initial
    values, late = [], []
    for k in range(steps):
        now_ns = k * GRID.step_ns
        for stamp, u in arrivals.get(now_ns, ()):
            queue.push(stamp, u)
            held = u  # the gate's last valid command
        command = policy.command(now_ns, applied_u, held)
        applied_u = command.value
        values.append(command.value)
        late.append(command.late)
    return values, late, policy


ARRIVALS = {0: [(0, 1.0)], 4 * MS: [(4 * MS, 2.0)]}  # none for the instants 2, 6 and 8 ms


def test_realtime_hold_fallback_holds_the_last_valid_command_at_late_instants():
    values, late, policy = _realtime_run(True, 0, ARRIVALS, 10)
    assert values == [1.0, 1.0, 1.0, 1.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0]
    assert late == [False, False, True, False, False, False, True, False, True, False]
    assert policy.late_steps == 3


def test_realtime_zero_fallback_applies_zero_at_late_instants_and_holds_it_between():
    values, late, policy = _realtime_run(False, 0, ARRIVALS, 10)
    assert values == [1.0, 1.0, 0.0, 0.0, 2.0, 2.0, 0.0, 0.0, 0.0, 0.0]
    assert policy.late_steps == 3


def test_realtime_delay_one_first_instant_applies_the_held_command_not_late():
    arrivals = {1 * MS: [(2 * MS, 3.0)], 3 * MS: [(4 * MS, 4.0)]}
    values, late, policy = _realtime_run(False, 1, arrivals, 6, initial=0.25)
    assert values == [0.25, 0.25, 3.0, 3.0, 4.0, 4.0]
    assert not any(late) and policy.late_steps == 0


def test_realtime_command_after_its_tick_is_late_and_dropped():
    arrivals = {0: [(0, 1.0)], 3 * MS: [(2 * MS, 5.0)]}  # the command of 2 ms came at 3 ms
    values, late, policy = _realtime_run(False, 0, arrivals, 5)
    assert values == [1.0, 1.0, 0.0, 0.0, 0.0]
    assert late == [False, False, True, False, True]
    assert len(policy.queue) == 0


def test_late_command_reported_on_the_first_and_every_hundredth():
    queue = DelayQueue(GRID, 0, 0)
    policy = RealtimeSteps(queue, True)
    reports = [n + 1 for n in range(2 * LATE_REPORT_EVERY + 1)
               if policy.command(2 * MS * (n + 1), 0.0, 0.0).report]
    assert reports == [1, LATE_REPORT_EVERY + 1, 2 * LATE_REPORT_EVERY + 1]


def test_fallback_may_change_between_steps():
    policy = RealtimeSteps(DelayQueue(GRID, 0, 0), True)
    assert policy.command(2 * MS, 0.0, 3.0).value == 3.0
    policy.hold_on_late = False
    assert policy.command(4 * MS, 3.0, 3.0).value == 0.0


def test_budget_due_on_every_window_after_the_first_tick():
    policy = RealtimeSteps(DelayQueue(GRID, 0, 0), True, check_ticks=5)
    due = []
    for k in range(16):
        policy.tick(k * 1e-3)
        due.append(policy.budget_due())
    assert [k + 1 for k, d in enumerate(due) if d] == [6, 11, 16]


def _judge(ticks, step_s=1e-3):
    policy = RealtimeSteps(DelayQueue(GRID, 0, 0), True, check_ticks=len(ticks) - 1)
    for wall in ticks:
        policy.tick(wall)
    return policy, policy.judge_budget(step_s)


def test_budget_at_start_holds_slow_or_tail():
    even = [k * 1e-3 for k in range(101)]
    _, judgement = _judge(even)
    assert judgement.outcome is BudgetOutcome.HOLDS and judgement.intervals == 100
    _, judgement = _judge([k * 1.1e-3 for k in range(101)])  # median 10 % long
    assert judgement.outcome is BudgetOutcome.SLOW
    # two intervals of three periods in a hundred: the median holds, the 99th percentile
    # (3 periods) does not, the factor 100 / 104 > 0.95 is no slow motion
    intervals = [1e-3] * 98 + [3e-3] * 2
    ticks = [sum(intervals[:k]) for k in range(101)]
    _, judgement = _judge(ticks)
    assert judgement.outcome is BudgetOutcome.TAIL
    assert judgement.verdict.factor == pytest.approx(100 / 104)


def test_budget_later_says_once_that_it_no_longer_holds():
    policy, first = _judge([k * 1e-3 for k in range(11)])
    assert first.outcome is BudgetOutcome.HOLDS
    outcomes = []
    wall = policy.tick_times[-1]
    for window in range(3):
        for _ in range(10):
            wall += 1.5e-3  # the machine got busier
            policy.tick(wall)
        outcomes.append(policy.judge_budget(1e-3).outcome)
    assert outcomes == [BudgetOutcome.NO_LONGER_HOLDS, BudgetOutcome.QUIET, BudgetOutcome.QUIET]


def test_realtime_stats():
    policy = RealtimeSteps(DelayQueue(GRID, 0, 0), True)
    assert policy.stats(1e-3)['realtime_factor'] == 0.0
    for wall in (0.0, 0.001, 0.002, 0.004):
        policy.tick(wall)
    stats = policy.stats(1e-3)
    assert stats['steps'] == 4 and stats['late_steps'] == 0
    assert stats['period_p50_s'] == pytest.approx(1e-3)
    assert stats['period_max_s'] == pytest.approx(2e-3)
    assert stats['realtime_factor'] == pytest.approx(0.75)


# --- StartGate ---------------------------------------------------------------------------------

def test_start_after_start_delay_from_the_discovery():
    gate = StartGate(0.5, 2.0)
    assert gate.check(0.0, 0, True) is StartState.NO_PUBLISHER
    assert gate.check(1.0, 1, True) is StartState.MATCHING  # discovered at 1 s
    assert gate.check(1.25, 1, True) is StartState.MATCHING
    assert gate.check(1.5, 1, True) is StartState.READY
    assert gate.discovered_at == 1.0


def test_a_lost_publisher_starts_the_wait_again():
    gate = StartGate(0.5, 2.0)
    gate.check(1.0, 1, True)
    assert gate.check(1.25, 0, True) is StartState.NO_PUBLISHER
    assert gate.check(1.5, 1, True) is StartState.MATCHING  # discovered again at 1.5 s
    assert gate.check(1.75, 1, True) is StartState.MATCHING
    assert gate.check(2.0, 1, True) is StartState.READY


def test_start_waits_for_the_recorder_and_says_so_once_after_warn_timeout():
    gate = StartGate(0.5, 2.0)
    states = [gate.check(now, 1, now >= 4.0) for now in (1.0, 1.25, 1.5, 2.5, 3.25, 3.5, 4.0)]
    assert states == [StartState.MATCHING, StartState.MATCHING, StartState.RECORDER,
                      StartState.RECORDER, StartState.RECORDER_OVERDUE, StartState.RECORDER,
                      StartState.READY]


def test_start_delay_zero_starts_at_the_discovery():
    assert StartGate(0.0, 2.0).check(3.0, 2, True) is StartState.READY


# --- ResendWatchdog ----------------------------------------------------------------------------

def _watch(watchdog, times, commands=()):
    """The lockstep watchdog's loop at the wall times ``times`` [s]: (resend times, warning
    times); a command comes at each of ``commands``."""
    resends, warnings = [], []
    for now in times:
        if any(abs(now - c) < 1e-12 for c in commands):
            watchdog.command(now)
            continue
        decision = watchdog.check(now)
        if decision.warn:
            watchdog.warned()
            warnings.append(now)
        if decision.resend:
            watchdog.published(now, resend=True)
            watchdog.resent(now, decision)
            resends.append(now)
    return resends, warnings


TICKS = [0.125 * k for k in range(1, 49)]  # a watchdog timer of 0.125 s, to 6 s


def test_resends_keep_the_resend_period_on_a_coarse_timer():
    resends, warnings = _watch(ResendWatchdog(0.5, 2.0, 0.0), TICKS[:24])
    # idle > 0.5 s first at 0.625 s; each next one is due 0.5 s after the previous was due
    assert resends == [0.625, 1.125, 1.625, 2.125, 2.625]
    assert warnings == [2.125]  # waited over 2 s: said once (resends do not restart the wait)


def test_a_command_restarts_both_clocks_and_allows_a_new_warning():
    resends, warnings = _watch(ResendWatchdog(0.5, 2.0, 0.0), TICKS, commands=(3.0,))
    assert resends == [0.625, 1.125, 1.625, 2.125, 2.625, 3.625, 4.125, 4.625, 5.125, 5.625]
    assert warnings == [2.125, 5.125]


def test_a_newly_published_state_restarts_the_wait_a_resend_does_not():
    watchdog = ResendWatchdog(0.5, 2.0, 0.0)
    watchdog.published(1.0, resend=True)
    decision = watchdog.check(2.25)
    assert decision.idle_s == 1.25 and decision.waited_s == 2.25 and decision.warn
    watchdog.published(2.0)
    decision = watchdog.check(2.25)
    assert decision.waited_s == 0.25 and not decision.warn and not decision.resend


def test_busy_plant_neither_resends_nor_warns():
    watchdog = ResendWatchdog(0.5, 2.0, 0.0)
    watchdog.busy(10.0)
    decision = watchdog.check(10.25)
    assert not decision.resend and not decision.warn


def test_realtime_plant_alone_after_warn_timeout_from_its_creation():
    gate = StartGate(0.5, 2.0, 10.0)
    assert [gate.alone(now) for now in (11.0, 12.0, 12.25)] == [False, False, True]
