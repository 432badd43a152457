"""Fault: the controller is killed mid-run and restarted; the plant is not.

Plant and controller run as processes; the test is the scenario and answers every state with
``desired_tip`` (re-sent states too, as the scenario node does). After about 300 steps the
controller gets SIGKILL: the lockstep plant then takes no step (the stamps stop; it only sends
the waiting state again). A new ``controller_node`` picks the loop up at the very stamp the
plant waits at, and the run goes on with new stamps and finite states.
"""

import math
import signal


from support.lockstep_driver import ScenarioStandIn


STEP_NS = 1_000_000
KILL_AFTER = 300  # steps
MORE = 300  # steps the restarted controller must take
START, RATE = 0.08, 0.05  # x_d = START + RATE t [m]


def desired(t_ns):
    return START + RATE * t_ns * 1e-9, RATE, 0.0


def test_restarted_controller_resumes_the_loop(graph):
    graph.start('plant_node', '-p', 'wall.enabled:=false', '-p', 'lockstep.start_delay:=0.2',
                '-p', 'lockstep.resend_period:=0.2')
    first = graph.start('controller_node')
    scenario = ScenarioStandIn(graph, desired)
    assert graph.spin_until(lambda: scenario.newest() >= KILL_AFTER * STEP_NS, 120), \
        'the loop did not start'
    first.send_signal(signal.SIGKILL)
    first.wait(timeout=30)

    # Controller gone: the plant waits. Commands already on the wire may still take a step
    # or two; then the stamps stop and the waiting state is only sent again (a state sent
    # twice is one the plant waits at).
    assert graph.spin_until(lambda: scenario.states.count(scenario.newest()) >= 2, 60), \
        'the plant did not send its waiting state again'
    waiting = scenario.newest()
    count = len(scenario.states)
    graph.spin_until(lambda: False, 2.0)
    assert scenario.newest() == waiting, 'the plant stepped without a controller'
    resent = scenario.states[count:]
    assert resent and set(resent) == {waiting}, 'the waiting state was not sent again'
    # (a SIGKILL in the middle of a publish may deliver the command of the waiting state to
    # some readers, this test's among them, and not to the plant: count what came before)
    answered_before = len(scenario.commands.get(waiting, []))

    # A new controller process: it declares its parameters afresh (the design is re-read
    # from them) and starts with eta = 0; it needs no history, only the waiting state, which
    # the plant sends again, and our desired_tip answering it.
    graph.start('controller_node')
    target = waiting + MORE * STEP_NS
    # (tip_state and contact_wrench are separate topics: wait for both of the target step)
    assert graph.spin_until(lambda: scenario.newest() >= target and target in scenario.tip,
                            120), 'the loop did not resume'

    # Resumed from the same stamp: the first command of the new controller answers the
    # waiting state, and the plant went on step by step from there (no gap, no restart).
    assert len(scenario.commands[waiting]) > answered_before
    stamps = sorted(set(scenario.states))
    assert stamps == [k * STEP_NS for k in range(len(stamps))]
    assert stamps[-1] >= target
    after = [t for t in stamps if waiting < t <= target]
    assert len(after) == MORE
    for t_ns in after:
        assert all(math.isfinite(v) for v in scenario.tip[t_ns]), t_ns
    # The states stay physical: no blow-up after the restart (the tip stays on the beam).
    assert all(abs(scenario.tip[t][0]) < 1.0 for t in after)
