"""flexlink_impedance_controller.control.core: the controller's run-time core, without ROS."""

import numpy as np
import pytest

from flexlink_impedance_controller.design.errors import DesignError
from flexlink_impedance_controller.control.sliding_mode import SlidingModeLaw
from flexlink_impedance_controller.control.core import ControllerCore, design_for_values
from flexlink_impedance_controller.design.settings import ControllerSettings

DEFAULTS = ControllerSettings.defaults().as_values()
STATE = dict(x=0.09, x_dot=0.01, q=np.array([1e-3, -2e-4]), q_dot=np.array([0.0, 0.01]),
             force=0.0, x_d=0.1, x_d_dot=0.05, x_d_ddot=0.0)


@pytest.mark.parametrize('changes, match', [
    ({'plant.modes': 1, 'design.modes': 2}, r'plant.modes = 1 refused: must be >= '
                                            r'design.modes = 2'),
    ({'plant.step': 0.0003}, r'control.period.*plant.step|plant.step.*control.period'),
    ({'impedance.mass': -1.0}, r'impedance.mass = -1.0 refused'),
])
def test_cross_parameter_rules_are_refused_with_both_values(changes, match):
    with pytest.raises(DesignError, match=match):
        design_for_values({**DEFAULTS, **changes})


def test_core_computes_what_the_law_of_its_design_computes():
    core = ControllerCore(DEFAULTS)
    design, analysis, warnings = design_for_values(DEFAULTS)
    reference = SlidingModeLaw(design)
    assert core.design.C.tolist() == design.C.tolist()
    for _ in range(3):
        assert core.compute(**STATE) == reference.compute(**STATE)


def test_a_change_is_staged_and_swapped_in_at_the_next_step_only():
    core = ControllerCore(DEFAULTS)
    before = core.compute(**STATE)
    accepted, reason = core.try_set({'impedance.stiffness': 20.0})
    assert accepted, reason
    # staged, not applied: the running design, its values and its version are kept
    assert core.pending and core.version == 1 and core.values['impedance.stiffness'] != 20.0
    after = core.compute(**STATE)
    assert not core.pending and core.version == 2
    assert core.values['impedance.stiffness'] == 20.0
    assert after != before  # the new target impedance acts from this step
    # setting the same values again stages nothing and keeps the version
    core.stage(dict(core.values))
    assert not core.pending and core.version == 2


def test_a_refused_change_leaves_the_running_design_untouched():
    core = ControllerCore(DEFAULTS)
    design = core.design
    accepted, reason = core.try_set({'impedance.mass': 0.0})
    assert not accepted and 'impedance.mass' in reason
    assert not core.pending and core.design is design and core.version == 1


def test_control_instants_follow_the_period_and_the_plant_step():
    core = ControllerCore({**DEFAULTS, 'plant.step': 0.0005, 'control.period': 0.001})
    instants = [k for k in range(8) if core.is_control_instant(k * 500_000)]
    assert instants == [0, 2, 4, 6]
    state = core.controller_state()
    assert state['gains_version'] == 1.0 and set(state) >= {'s', 'u', 'e', 'eta', 'x_d'}
