"""The built-in laws' compiled copies against the laws' own ``command``, bit for bit.

Each copy (``runs/compiled_laws.py``) is called on the law's compiled form and running states
for drawn control instants, beside the law itself: the same command, the same outputs and the
same states after it, and nothing advanced on a non-finite command.
"""

import math

import numpy as np
import pytest

from flexlink_impedance_controller.control.core import ControllerCore
from flexlink_impedance_controller.control.law_interface import (
    CompiledKind, Desired, Measurement)
from flexlink_impedance_controller.runs.compiled_laws import (
    collocated_command, lqr_command, sliding_mode_command)

from support.laws import DEFAULTS

N_MODES = 4
LAWS = {
    'sliding_mode': {},
    'sliding_mode delay 1': {'control.delay_steps': 1},
    'sliding_mode 2 design modes': {'design.modes': 2,
                                    'vibration.poles': DEFAULTS['vibration.poles'][:4]},
    'collocated_pd': {'controller.law': 'collocated_pd', 'validation.strict': False},
    'lqr_impedance': {'controller.law': 'lqr_impedance', 'validation.strict': False},
}


def compiled(law, w, measurement, desired):
    """The compiled copy of ``law``'s command on the augmented plant state ``w``."""
    form, state = law.compiled_form(), law.running_state()
    outputs = np.full(3, -1.0)
    x, x_dot, force = measurement.x, measurement.x_dot, measurement.force
    if form.kind is CompiledKind.SLIDING_MODE:
        n_design = form.n_design
        delay = form.predictor is not None
        predict = form.predictor if delay else np.zeros((1, 1))
        u = sliding_mode_command(state, form.gains, form.rows, predict, int(delay), n_design,
                                 N_MODES, w, x, x_dot, force, *desired,
                                 np.empty(2 * n_design + 3), np.empty(2 * n_design + 5),
                                 np.empty(2 * n_design + 2), np.empty(3), outputs)
    elif form.kind is CompiledKind.COLLOCATED_PD:
        u = collocated_command(state, form.gains, w[0], w[N_MODES + 1], x, x_dot, force,
                               *desired, outputs)
    else:
        u = lqr_command(state, form.gains, form.rows, N_MODES, w, x, x_dot, force, *desired,
                        np.empty(2 * N_MODES + 2), outputs)
    return u, tuple(outputs), state


def instants(count, seed):
    rng = np.random.default_rng(seed)
    for k in range(count):
        z = np.concatenate(([0.09 + rng.normal(0, 1e-3)], rng.normal(0, 1e-3, N_MODES),
                            [rng.normal(0, 1e-2)], rng.normal(0, 1e-2, N_MODES)))
        w = np.concatenate((z, [rng.normal(0, 5.0), 1.0]))
        measurement = Measurement(z[0], z[N_MODES + 1], z[1:N_MODES + 1].copy(),
                                  z[N_MODES + 2:].copy(), 0.08 + rng.normal(0, 1e-3),
                                  rng.normal(0, 1e-2), max(0.0, rng.normal(0.5, 0.5)))
        yield w, measurement, Desired(0.08 + 0.05e-3 * k, 0.05, rng.normal(0, 0.1))


@pytest.mark.parametrize('name', list(LAWS))
def test_each_compiled_copy_gives_the_laws_own_command_outputs_and_states(name):
    core = ControllerCore({**DEFAULTS, **LAWS[name]})
    drawn = instants(41, seed=11)
    _, m, desired = next(drawn)  # the core's first instant (a reset for collocated_pd)
    core.compute(m.x, m.x_dot, m.q, m.q_dot, m.force, *desired, m.theta, m.theta_dot)
    for w, measurement, desired in drawn:
        before = core.law.running_state()
        u_copy, outputs, state = compiled(core.law, w, measurement, desired)
        m = measurement
        u = core.compute(m.x, m.x_dot, m.q, m.q_dot, m.force, *desired, m.theta, m.theta_dot)
        assert math.isfinite(u) and u_copy == u
        np.testing.assert_array_equal(outputs, core.last_outputs())  # NaN where NaN
        np.testing.assert_array_equal(state, core.law.running_state())
        assert not np.array_equal(before, state)  # the states did advance


@pytest.mark.parametrize('name', ['sliding_mode', 'collocated_pd', 'lqr_impedance'])
def test_a_non_finite_command_advances_nothing(name):
    core = ControllerCore({**DEFAULTS, **LAWS[name]})
    w, measurement, desired = next(instants(1, seed=3))
    core.compute(measurement.x, measurement.x_dot, measurement.q, measurement.q_dot,
                 measurement.force, *desired, measurement.theta, measurement.theta_dot)
    huge = Desired(desired.x_d, desired.x_d_dot, math.inf)  # an infinite reference acceleration
    before = core.law.running_state()
    u, outputs, state = compiled(core.law, w, measurement, huge)
    assert not math.isfinite(u)
    np.testing.assert_array_equal(state, before)
    assert outputs == (-1.0, -1.0, -1.0)  # nothing written
