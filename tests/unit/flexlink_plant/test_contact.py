"""flexlink_plant.contact: the wall's force law, the contact predicate and the regimes."""

import math

import numpy as np
import pytest

from flexlink_plant.contact import (
    CONTACT, contact_force, contact_margin, FREE, in_contact, locate_crossing, Regime, wall_rows,
    WallParameters)
from flexlink_plant.model import ModalModel, PAPER_BEAM
from flexlink_plant.plant import FlexiblePlant


def test_contact_needs_penetration_and_a_positive_force_law():
    assert in_contact(1e-6, 0.1)
    assert not in_contact(0.0, 0.1)       # touching is not contact
    assert not in_contact(1e-6, -0.1)     # a damper pulling would: the tip is leaving
    assert not in_contact(-1e-6, 0.1)
    assert not in_contact(float('nan'), 1.0)


def test_margin_is_positive_exactly_where_the_predicate_holds():
    penetration = np.array([1.0, 1.0, -1.0, 0.0, 2.0])
    force = np.array([1.0, -1.0, 1.0, 1.0, 0.5])
    margin = contact_margin(penetration, force)
    np.testing.assert_array_equal(margin, [1.0, -1.0, -1.0, 0.0, 0.5])
    assert list(margin > 0.0) == [in_contact(p, f) for p, f in zip(penetration, force)]


def test_force_is_never_negative_and_zero_when_free():
    assert contact_force(2.5, CONTACT) == 2.5
    assert contact_force(-1e-9, CONTACT) == 0.0
    assert contact_force(2.5, FREE) == 0.0
    assert Regime(1) is CONTACT and int(FREE) == 0


def test_wall_rows_give_penetration_and_the_kelvin_voigt_law():
    wall = WallParameters.defaults(position=0.2, stiffness=1000.0, damping=3.0)
    hx, hv = np.array([2.0, 0.5]), np.array([0.0, 1.0])
    penetration, force = wall_rows(hx, hv, wall)
    w = np.array([0.15, 0.4, 7.0, 1.0])  # state (2), command, 1
    delta = hx @ w[:2] - 0.2
    delta_dot = hv @ w[:2]
    assert penetration @ w == pytest.approx(delta)
    assert force @ w == pytest.approx(1000.0 * delta + 3.0 * delta_dot)
    assert penetration[2] == force[2] == 0.0  # the command does not enter
    with pytest.raises(TypeError, match='WallParameters'):
        wall_rows(hx, hv, {'stiffness': 1.0})


def test_an_inactive_wall_exerts_no_force():
    assert not WallParameters.defaults(enabled=False).active
    assert not WallParameters.defaults(stiffness=0.0, damping=0.0).active
    plant = FlexiblePlant(ModalModel(PAPER_BEAM, 2), WallParameters.defaults(enabled=False))
    plant.reset(1.0)  # far beyond the wall's position
    assert not plant.in_contact and plant.contact_force() == 0.0


def test_the_plant_decides_contact_with_the_one_predicate():
    wall = WallParameters.defaults(position=0.16, stiffness=100.0, damping=0.0)
    plant = FlexiblePlant(ModalModel(PAPER_BEAM, 2), wall)
    for tip, expected in ((0.17, True), (0.16, False), (0.15, False)):
        plant.reset(tip)
        assert plant.in_contact is expected
        assert plant.contact_force() == pytest.approx(max(0.0, 100.0 * (tip - 0.16)))


@pytest.mark.parametrize('function, derivative, low, high, root', [
    # a mode's swing: cos(w t) = 0.3
    (lambda t: math.cos(350.0 * t) - 0.3, lambda t: -350.0 * math.sin(350.0 * t),
     0.0, 4e-3, math.acos(0.3) / 350.0),
    # a flat crossing (cubic): Newton alone crawls, the bracket keeps it moving
    (lambda t: (t - 3e-4) ** 3, lambda t: 3.0 * (t - 3e-4) ** 2, 0.0, 1e-3, 3e-4),
    # the contact margin min(delta, f / k): a kink next to the root
    (lambda t: min(t - 2e-4, 0.5 * (t - 2.5e-4)),
     lambda t: 1.0 if t - 2e-4 <= 0.5 * (t - 2.5e-4) else 0.5, 0.0, 1e-3, 2.5e-4),
], ids=['cosine', 'cubic', 'kink'])
def test_crossing_is_located_to_the_tolerance(function, derivative, low, high, root):
    calls = []

    def evaluate(t):
        calls.append(t)
        return function(t), derivative(t), np.array([t])

    tolerance = 1e-13
    # the end value at high is only an estimate (here off by a factor of 3)
    t, state = locate_crossing(evaluate, low, high, function(low), 3.0 * function(high),
                               tolerance)
    assert low <= t <= high
    assert abs(t - root) <= 2 * tolerance + 1e-15 * root or function(t) == 0.0
    assert state[0] == t  # the state returned is the one evaluated at t
    assert len(calls) < 80
