"""The compiled contact-change step (``fast_events.event_step``) against the plant's own.

Bit for bit: one plant step with contact changes from many drawn states, in both regimes and
through a damped wall, and whole bouncing runs in which no step goes back to Python for a
contact change.
"""

from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import expm

from flexlink_impedance_controller.runs.reference_engine import run_batch
from flexlink_impedance_controller.runs.compiled_engine import run_fast
from flexlink_impedance_controller.runs.compiled_events import EVENT_DONE, event_step
from flexlink_impedance_controller.scenario.schema import load_scenario
from flexlink_plant.contact import CONTACT, FREE
from flexlink_plant.model import ModalModel, PAPER_BEAM
from flexlink_plant.plant import (
    EVENT_LEVELS, EVENT_MIN_DWELL, EVENT_TOLERANCE, FlexiblePlant, moved_state)
from flexlink_plant.contact import WallParameters

from unit.flexlink_impedance_controller.runs.test_compiled_engine import (
    assert_same, gated_reference)

SCENARIO_DIR = Path(__file__).resolve().parents[4] / 'scenarios'
#: A stiff wall: case (a) bounces about 50 times in 5 s against it.
BOUNCING = ['wall.stiffness=10000']


def compiled_step(plant, u):
    """The compiled event step from the plant's state: (status, state, regime, changes)."""
    data = plant.stepping_data()
    w = plant.augmented_state
    w[plant.n_states] = u
    out = data.stacked[plant.regime] @ w
    return event_step(w, int(plant.regime), out, plant.step_s, *data.grid_counts,
                      *data.levels, *data.event_stacks, *data.fastest, data.level_scale,
                      EVENT_LEVELS, EVENT_MIN_DWELL, EVENT_TOLERANCE)


@pytest.mark.parametrize('stiffness, damping', [(5000.0, 0.0), (5000.0, 0.5), (1e6, 0.5)])
def test_event_step_equals_the_plants_own(stiffness, damping):
    """From drawn states near the wall, both regimes: the same state, regime and changes.

    Each step with a change also runs the search on the rest of the step (its own sub-grid
    and levels), where a second change would be located.
    """
    model = ModalModel(PAPER_BEAM, 4)
    wall = WallParameters.defaults(position=0.16, stiffness=stiffness, damping=damping)
    plant = FlexiblePlant(model, wall, 1e-3)
    rng = np.random.default_rng(23)
    compared = {FREE: 0, CONTACT: 0}
    for _ in range(400):
        tip = 0.16 + rng.uniform(-2e-3, 2e-3)
        q = rng.normal(0.0, 2e-3, 4)
        q_dot = rng.normal(0.0, 0.05, 4)
        plant.reset(tip, theta_dot=rng.normal(0.0, 1.0), q=q, q_dot=q_dot)
        u = float(rng.normal(0.0, 20.0))
        regime = plant._regime
        status, state, new_regime, changes = compiled_step(plant, u)
        before = len(plant.contact_events)
        plant.step(u)
        located = len(plant.contact_events) - before
        if located == 0 and new_regime == regime and status == EVENT_DONE:
            # No change located by either (or a grazing touch): the states still agree.
            assert np.array_equal(state[:plant.n_states], plant.state)
            continue
        assert status == EVENT_DONE
        assert changes == located
        assert new_regime == plant._regime
        assert np.array_equal(state, plant._w), 'the compiled step differs from the plant'
        compared[regime] += 1
    assert compared[FREE] >= 20 and compared[CONTACT] >= 20  # both regimes are exercised


def test_moved_state_is_the_matrix_exponential():
    """The binary levels give expm(M t) w to rounding (an independent reference: SciPy)."""
    model = ModalModel(PAPER_BEAM, 4)
    plant = FlexiblePlant(model, WallParameters.defaults(position=0.16, stiffness=1000.0,
                                                         damping=0.2), 1e-3)
    rng = np.random.default_rng(5)
    for regime in (FREE, CONTACT):
        matrix = plant._matrices[regime]
        for t in rng.uniform(0.0, 1e-3, 20):
            w = np.concatenate((rng.normal(0.0, 0.1, plant.n_states), [rng.normal(), 1.0]))
            expected = expm(matrix * t) @ w
            moved = moved_state(plant.levels(regime), plant._level_scale, w, float(t))
            np.testing.assert_allclose(moved, expected, rtol=0.0,
                                       atol=1e-12 * np.max(np.abs(expected)))


@pytest.fixture(scope='module')
def case_a():
    return load_scenario(SCENARIO_DIR / 'case_a.yaml')


def test_bouncing_run_is_compiled_through_its_contact_changes(case_a):
    """Case (a) against a stiff wall: ~50 contact changes, none handed back to Python."""
    fast = run_fast(case_a, BOUNCING, 5.0)
    reference = run_batch(case_a, BOUNCING, 5.0)
    gated = gated_reference(case_a, BOUNCING, 5.0)
    located = len(gated['contact_events'])
    assert located >= 30  # the run does bounce
    assert fast.run.metadata['hand_backs']['contact_change'] == 0
    assert fast.run.metadata['compiled_contact_changes'] == located
    # What still goes back (by construction): detection completing, the staged design.
    assert fast.run.metadata['hand_backs']['detection'] == 1
    assert sum(fast.run.metadata['hand_backs'].values()) <= 2
    assert_same(fast.run, reference.run)
    assert_same(fast.run, gated)
    assert fast.run.events == reference.run.events
