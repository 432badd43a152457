"""Tests of scenario.schedule: the pipelined schedule of a scenario on the step grid."""

import pytest

from support.scenario_files import VALID, write
from flexlink_impedance_controller.scenario.schedule import Phase, ScenarioSchedule, SwitchAction
from flexlink_impedance_controller.scenario.schema import load_scenario
from flexlink_msgs_py.contract import ScenarioEvent


def make_schedule(tmp_path, debounce=3, threshold=0.05):
    text = VALID.replace('debounce_steps: 3', f'debounce_steps: {debounce}')
    text = text.replace('force_threshold: 0.05', f'force_threshold: {threshold}')
    return ScenarioSchedule(load_scenario(write(tmp_path, text)), 1_000_000)


def test_switch_at_the_step_where_debounce_completes(tmp_path):
    schedule = make_schedule(tmp_path)
    forces = [0.0, 0.0, 0.06, 0.07, 0.01, 0.06, 0.06, 0.04, 0.1, 0.2, 0.3, 0.4, 0.5]
    due = {}
    for index, force in enumerate(forces):
        actions = schedule.update(index, force)
        if actions:
            due[index] = actions
        assert schedule.phase is (Phase.CONTACT if index >= 10 else Phase.FREE)
    assert list(due) == [10]  # 8, 9, 10 are the first three consecutive above 0.05
    whats = [a.what for a in due[10]]
    assert whats == [ScenarioEvent.CONTACT_GAINS, ScenarioEvent.CONTACT_DESIRED]
    # The event's text itself: the engines and the scenario node write it as it is.
    assert [type(what) for what in whats] == [str, str]
    assert whats == ['contact_gains', 'contact_desired']
    assert due[10][0].parameters == {'impedance.stiffness': 12.5}
    assert due[10][1].desired_position_m == pytest.approx(0.18)
    assert due[10][1].time_ns == 10_000_000
    assert due[10][1].time_s == pytest.approx(0.01)
    assert schedule.switch_step_index == 10
    assert schedule.switch_time_s == pytest.approx(0.01)


def test_threshold_is_strict_and_debounce_one(tmp_path):
    schedule = make_schedule(tmp_path, debounce=1)
    assert schedule.update(0, 0.05) == []  # equal is not above
    assert schedule.update(1, float('nan')) == []
    assert len(schedule.update(2, 0.0500001)) == 2


def test_switch_happens_once(tmp_path):
    schedule = make_schedule(tmp_path, debounce=2)
    count = sum(len(schedule.update(i, 1.0)) > 0 for i in range(50))
    assert count == 1
    assert schedule.switch_step_index == 1
    # force lost and regained: no second switch
    assert all(schedule.update(i, f) == [] for i, f in zip(range(50, 60), [0.0, 1, 1, 1] * 3))
    assert schedule.phase is Phase.CONTACT


def test_repeated_and_skipped_steps(tmp_path):
    schedule = make_schedule(tmp_path, debounce=3)
    assert schedule.update(0, 1.0) == []
    assert schedule.update(1, 1.0) == []
    assert schedule.update(1, 1.0) == []  # resent state: ignored, not counted twice
    assert schedule.update(3, 1.0) == []  # step 2 missing: the run restarts
    assert schedule.update(4, 1.0) == []
    assert schedule.update(5, 1.0) != []
    with pytest.raises(ValueError, match='went back'):
        schedule.update(4, 1.0)


def test_desired_phases(tmp_path):
    schedule = make_schedule(tmp_path, debounce=1)
    x_d, x_d_dot, x_d_ddot = schedule.desired(1.0)
    assert (x_d, x_d_dot, x_d_ddot) == (pytest.approx(0.13), 0.05, 0.0)
    schedule.update(0, 1.0)
    assert schedule.desired(1.0) == (pytest.approx(0.18), 0.0, 0.0)
    assert schedule.desired(4.0) == (pytest.approx(0.18), 0.0, 0.0)


def test_finished_and_initial_parameters(tmp_path):
    schedule = make_schedule(tmp_path)
    assert not schedule.finished(1999)
    assert schedule.finished(2000)
    plant, controller = schedule.initial_parameters()
    assert plant == {'wall.position': 0.16, 'wall.stiffness': 100.0}
    assert controller == {'impedance.mass': 0.06, 'impedance.stiffness': 16.0}


def test_no_contact_section_never_switches(tmp_path):
    text = VALID[:VALID.index('contact:')]
    schedule = ScenarioSchedule(load_scenario(write(tmp_path, text)), 1_000_000)
    assert all(schedule.update(i, 10.0) == [] for i in range(10))
    assert schedule.phase is Phase.FREE


def test_schedule_input_checks(tmp_path):
    scenario = load_scenario(write(tmp_path, VALID))
    with pytest.raises(TypeError):
        ScenarioSchedule(scenario, 0.001)
    with pytest.raises(ValueError):
        ScenarioSchedule(scenario, 0)
    with pytest.raises(TypeError):
        ScenarioSchedule({'name': 'x'}, 1000)


def test_the_actions_describe_themselves_for_scenario_events(tmp_path):
    schedule = make_schedule(tmp_path, debounce=1)
    gains, desired = schedule.update(7, 1.0)
    assert (gains.step_index, desired.step_index) == (7, 7)
    assert gains.time_ns == 7_000_000 and gains.time_s == 0.007  # 7e6 / 1e9, rounded once
    assert gains.describe() == f'impedance.stiffness = 12.5; {gains.reason}'
    assert desired.describe() == f'x_d = 0.18 m; {desired.reason}'
    assert gains.reason  # names the cause
    bare = SwitchAction(ScenarioEvent.CONTACT_GAINS, 1, 1000, reason='forced')
    assert bare.describe() == 'forced'
