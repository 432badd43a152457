"""Plant and controller nodes in lockstep, driven by the test as the scenario (no launch).

The test answers every state with a ramp x_d on ``desired_tip``, re-tunes the controller
through its ``set_parameters`` service between two steps, and compares everything with the
same loop run on the cores without ROS.
"""

import numpy as np

from flexlink_impedance_controller.control.core import ControllerCore
from flexlink_impedance_controller.design.settings import CONTROLLER_NODE_SPECS
from flexlink_plant.model import ModalModel
from flexlink_plant.plant import FlexiblePlant
from flexlink_plant.contact import WallParameters

from support.lockstep_driver import ScenarioStandIn


STEPS = 1200
RETUNE_AT = 800  # the accepted change is made while the state of this step waits
REFUSE_AT = 400
START, RATE = 0.08, 0.05  # x_d = START + RATE t [m]
RETUNE = {'impedance.stiffness': 12.0, 'impedance.damping': 1.9}
# alpha T_c = 3 puts a sampled eigenvalue outside the unit circle at T_c = 1 ms.
UNSTABLE = {'reaching.alpha': 3000.0}


def desired(t_ns):
    return START + RATE * t_ns * 1e-9, RATE, 0.0


def reference_loop():
    """The same run on the cores: refused change ignored, accepted one staged."""
    model = ModalModel(n_modes=4)
    plant = FlexiblePlant(model, WallParameters.defaults(enabled=False), 1e-3)
    plant.reset(START)
    core = ControllerCore({spec.name: spec.default for spec in CONTROLLER_NODE_SPECS})
    commands, tips = [], []
    for k in range(STEPS):
        sample = plant.sample()
        tips.append(sample.x)
        if k == REFUSE_AT:
            accepted, _ = core.try_set(UNSTABLE)
            assert not accepted
        if k == RETUNE_AT:
            accepted, reason = core.try_set(RETUNE)
            assert accepted, reason
        u = core.compute(sample.x, sample.x_dot, sample.q, sample.q_dot, sample.force,
                         *desired(sample.t_ns))
        commands.append(u)
        plant.step(u)
    return np.array(commands), np.array(tips)


def test_lockstep_tracking_refusal_and_bumpless_retune(graph):
    graph.start('plant_node', '-p', 'wall.enabled:=false')
    graph.start('controller_node')
    scenario = ScenarioStandIn(graph, desired, steps=STEPS)

    def run_until(step):
        stamp = (step - 1) * 1_000_000
        assert graph.spin_until(lambda: stamp in scenario.commands
                                and stamp in scenario.controller, 120), \
            f'no command for step {step - 1}'

    scenario.hold_at = REFUSE_AT
    run_until(REFUSE_AT)
    assert graph.spin_until(lambda: scenario.waiting is not None, 30)
    result, = graph.set_parameters('impedance_controller', UNSTABLE)
    assert not result.successful
    assert 'spectral radius' in result.reason and 'control.period' in result.reason
    values = graph.get_parameters('impedance_controller', ['reaching.alpha'])
    assert values['reaching.alpha'] == 1000.0
    scenario.hold_at = RETUNE_AT
    scenario.answer(scenario.waiting)
    scenario.waiting = None

    run_until(RETUNE_AT)
    assert graph.spin_until(lambda: scenario.waiting is not None, 30)
    result = graph.set_parameters_atomically('impedance_controller', RETUNE)
    assert result.successful, result.reason
    scenario.hold_at = None
    scenario.answer(scenario.waiting)
    run_until(STEPS)

    stamps = [k * 1_000_000 for k in range(STEPS)]
    commands = np.array([scenario.commands[t][0] for t in stamps])
    tips = np.array([scenario.tip[t][0] for t in stamps])
    expected_commands, expected_tips = reference_loop()
    # The node runs the core: same commands and same motion, refused change ignored.
    np.testing.assert_allclose(commands, expected_commands, rtol=0, atol=1e-9)
    np.testing.assert_allclose(tips, expected_tips, rtol=0, atol=1e-12)

    # It tracks the ramp: after the start-up transient the error stays a small part of
    # the distance travelled.
    t = np.arange(STEPS) * 1e-3
    error = tips - (START + RATE * t)
    travel = RATE * t[-1]
    assert np.max(np.abs(error[t > 0.5])) < 0.2 * travel

    # Versions: the refused change did not count; the accepted one did, at RETUNE_AT.
    versions = np.array([scenario.controller[t]['gains_version'] for t in stamps])
    assert set(versions[:RETUNE_AT]) == {1.0}
    assert set(versions[RETUNE_AT:]) == {2.0}

    # Bumpless: s and u do not jump at the re-tune more than they move on ordinary steps.
    s = np.array([scenario.controller[t]['s'] for t in stamps])
    window = slice(RETUNE_AT - 50, RETUNE_AT + 50)
    ordinary_u = np.max(np.abs(np.diff(commands[window])[np.arange(99) != 49]))
    ordinary_s = np.max(np.abs(np.diff(s[window])[np.arange(99) != 49]))
    assert abs(commands[RETUNE_AT] - commands[RETUNE_AT - 1]) <= 2.0 * ordinary_u
    assert abs(s[RETUNE_AT] - s[RETUNE_AT - 1]) <= 2.0 * ordinary_s
