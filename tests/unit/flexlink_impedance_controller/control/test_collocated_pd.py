"""Tests of control.collocated_pd: the collocated hub PD under a rigid-model impedance outer
loop (docs/baseline-collocated.md), against hand computations of its equations."""

import math

import numpy as np
import pytest

from flexlink_impedance_controller.control.collocated_pd import (
    CollocatedDesign, CollocatedImpedanceLaw)
from flexlink_impedance_controller.control.core import ControllerCore
from flexlink_impedance_controller.control.law_interface import Desired, Measurement
from flexlink_impedance_controller.design.errors import DesignError
from flexlink_impedance_controller.design.settings import CONTROLLER_NODE_SPECS
from flexlink_plant.model import BeamParameters, modal_model
from flexlink_plant.params import BEAM_SPECS

DEFAULTS = {spec.name: spec.default for spec in CONTROLLER_NODE_SPECS}
VALUES = {**DEFAULTS, 'controller.law': 'collocated_pd', 'validation.strict': False}


def plant_model():
    return modal_model(BeamParameters.from_values({s.name: s.default for s in BEAM_SPECS}), 4)


def test_the_collocated_linear_form_gives_the_commands_of_the_law():
    model = plant_model()
    core = ControllerCore(VALUES)
    law, linear = core.law, CollocatedImpedanceLaw.linear_form(core.design, model)
    rng = np.random.default_rng(11)
    xi = None
    for _ in range(30):
        theta, theta_dot, x, x_dot, f = rng.normal(size=5)
        q, q_dot = rng.normal(size=4), rng.normal(size=4)
        m = Measurement(theta, theta_dot, q, q_dot, x, x_dot, f)
        if xi is None:
            law.reset(m)
            xi = 0.9 * np.array([theta, theta_dot])  # the reference starts at the rigid tip
        y = np.concatenate(([theta, theta_dot, x, x_dot, f], q, q_dot))
        u = law.command(m, Desired(0.0, 0.0, 0.0))
        assert float(linear.C @ xi + linear.D @ y) == pytest.approx(u, rel=1e-9, abs=1e-12)
        xi = linear.A @ xi + linear.B @ y


def test_the_design_gains_are_the_hub_pd_of_its_bandwidth_and_damping_ratio():
    design = CollocatedDesign({**VALUES, 'collocated.bandwidth': 20.0,
                               'collocated.damping_ratio': 0.7, 'impedance.mass': 0.06,
                               'impedance.damping': 2.1, 'impedance.stiffness': 16.0,
                               'beam.length': 0.9, 'control.period': 0.002})
    assert design.k_p == 400.0  # omega_h^2
    assert design.k_d == pytest.approx(28.0, rel=1e-15)  # 2 zeta_h omega_h
    assert (design.mass, design.damping, design.stiffness) == (0.06, 2.1, 16.0)
    assert (design.length, design.period) == (0.9, 0.002)


def test_two_commands_by_hand_with_the_reference_advanced_by_forward_euler():
    values = {**VALUES, 'collocated.bandwidth': 10.0, 'collocated.damping_ratio': 0.5,
              'impedance.mass': 0.1, 'impedance.damping': 2.0, 'impedance.stiffness': 20.0,
              'beam.length': 0.8, 'control.period': 0.01}
    law = CollocatedImpedanceLaw(CollocatedDesign(values))
    q = np.zeros(4)
    start = Measurement(0.2, 0.5, q, q, 0.17, 0.41, 0.0)
    law.reset(start)
    desired = Desired(0.15, 0.1, 0.0)
    # x_r = l theta = 0.16 m, x_r' = l theta' = 0.4 m/s; the hub error is zero.
    x_r, x_r_dot = 0.16, 0.4
    force = 0.3
    x_r_ddot = -(2.0 * (x_r_dot - 0.1) + 20.0 * (x_r - 0.15) + force) / 0.1  # -11 m/s^2
    u = law.command(Measurement(0.2, 0.5, q, q, 0.17, 0.41, force), desired)
    assert u == pytest.approx(x_r_ddot / 0.8, rel=1e-12)
    # The realised impedance error: M (x_r'' - x_d'') + C e' + K e + f, with the measured tip.
    assert law.state()['impedance_error'] == pytest.approx(
        0.1 * x_r_ddot + 2.0 * (0.41 - 0.1) + 20.0 * (0.17 - 0.15) + force, rel=1e-12)
    assert math.isnan(law.state()['s']) and math.isnan(law.state()['eta'])
    # One period later: x_r += T x_r', x_r' += T x_r''; the hub now lags the reference.
    x_r, x_r_dot = x_r + 0.01 * x_r_dot, x_r_dot + 0.01 * x_r_ddot
    theta, theta_dot = 0.203, 0.45
    x_r_ddot = -(2.0 * (x_r_dot - 0.1) + 20.0 * (x_r - 0.15) + force) / 0.1
    expected = (x_r_ddot / 0.8 + 10.0 * (x_r_dot / 0.8 - theta_dot)
                + 100.0 * (x_r / 0.8 - theta))
    u = law.command(Measurement(theta, theta_dot, q, q, 0.171, 0.4, force), desired)
    assert u == pytest.approx(expected, rel=1e-12)


def test_retune_keeps_the_reference_and_a_non_finite_command_does_not_advance_it():
    values = {**VALUES, 'control.period': 0.01, 'beam.length': 0.9, 'impedance.mass': 0.06,
              'impedance.stiffness': 16.0}
    law = CollocatedImpedanceLaw(CollocatedDesign(values))
    q = np.zeros(4)
    law.reset(Measurement(0.2, 0.0, q, q, 0.18, 0.0, 0.0))  # x_r = 0.18 m at rest
    desired = Desired(0.17, 0.0, 0.0)
    # A NaN force gives a NaN command: the reference stays where it was.
    assert math.isnan(law.command(Measurement(0.2, 0.0, q, q, 0.18, 0.0, math.nan), desired))
    assert law.retune(CollocatedDesign({**values, 'impedance.stiffness': 30.0})) == {
        'bumpless': False}
    u = law.command(Measurement(0.2, 0.0, q, q, 0.18, 0.0, 0.0), desired)
    # The new K on the old reference: x_r'' = -K (x_r - x_d) / M = -30 * 0.01 / 0.06 = -5 m/s^2,
    # the hub on the reference (x_r / l = theta, x_r' = theta' = 0): u = x_r'' / l.
    assert u == pytest.approx(-5.0 / 0.9, rel=1e-9)


def test_a_command_delay_is_refused_naming_the_law():
    with pytest.raises(DesignError, match=r'control.delay_steps = 1 refused by collocated_pd: '
                       r'the law does not predict \(use 0\)'):
        CollocatedImpedanceLaw.check({**VALUES, 'control.delay_steps': 1}, plant_model())
