"""The control-law interface: loading, bad laws, faults during a run, the example law.

``controller.law`` chooses the law on the one parameter route. A law that cannot be used is
refused before anything starts with one line naming it (exit 2); a law that fails during a run
gives NaN, which the plant's command gate refuses and counts while it holds the last valid
command, the same in the batch engine and the node graph. The example law of ``examples/``
runs in ``flexlink batch`` and in the four-process graph bit for bit, and the compiled engine
falls back to the reference engine for it, saying so once.
"""


import numpy as np
import pytest

from flexlink_examples.hub_impedance import HubImpedanceDesign, HubImpedanceLaw
from flexlink_impedance_controller.runs.reference_engine import run_batch
from flexlink_impedance_controller.control.law_interface import (
    BUILT_IN_LAWS, bumpless_state, check_linear_loop, CompiledInstant, ControlLaw, Desired,
    LawError, LinearLaw, load_law, Measurement, measurement_vector_size, sampled_linear_loop)
from flexlink_impedance_controller.design.errors import DesignError
from flexlink_impedance_controller.runs.compiled_engine import run_fast
from flexlink_impedance_controller.control.sliding_mode import SlidingModeLaw
from flexlink_impedance_controller.control.core import ControllerCore
from flexlink_impedance_controller.scenario.schema import load_scenario
from flexlink_impedance_controller.design.settings import CONTROLLER_NODE_SPECS
from flexlink_plant.model import BeamParameters, modal_model
from flexlink_plant.params import BEAM_SPECS

from support.laws import CASE_A, DEFAULTS, EXAMPLE, EXAMPLE_SETS


def plant_model():
    return modal_model(BeamParameters.from_values({s.name: s.default for s in BEAM_SPECS}), 4)


# --- the interface ------------------------------------------------------------------------

def test_the_built_in_law_is_the_sliding_mode_law_and_the_default():
    assert load_law('sliding_mode') is SlidingModeLaw
    assert issubclass(SlidingModeLaw, ControlLaw)
    core = ControllerCore(DEFAULTS)
    assert type(core.law) is SlidingModeLaw and not core.needs_hub_state
    assert 'controller.law' not in SlidingModeLaw.parameters.names


def test_the_core_runs_the_sliding_mode_law_through_the_interface_unchanged():
    core = ControllerCore(DEFAULTS)
    reference = SlidingModeLaw(core.design)
    rng = np.random.default_rng(3)
    for _ in range(20):
        q, q_dot = rng.normal(0, 1e-3, 4), rng.normal(0, 1e-2, 4)
        x, x_dot, f, x_d = 0.08 + rng.normal(0, 1e-3), rng.normal(0, 1e-2), 0.0, 0.08
        u = core.compute(x, x_dot, q, q_dot, f, x_d, 0.05, 0.0)
        assert u == reference.compute(x, x_dot, q, q_dot, f, x_d, 0.05, 0.0)
        assert core.last_outputs() == reference.last_step()[:3]


@pytest.mark.parametrize('name, needle', [
    ('pid', "controller.law = 'pid' refused: unknown law; expected one of collocated_pd, "
            'lqr_impedance, sliding_mode or package.module:Class'),
    ('nosuchmodule_xyz:Law', 'module nosuchmodule_xyz fails to import (ModuleNotFoundError'),
    ('broken:Law', 'module broken fails to import (ImportError: needs a GPU)'),
    ('badlaws:Missing', 'module badlaws has no Missing'),
    ('badlaws:NotALaw', 'NotALaw does not implement the control-law interface'),
    ('badlaws:Incomplete', 'Incomplete does not implement __init__, check, command, reset'),
])
def test_a_law_that_cannot_be_loaded_is_refused_naming_it(bad_laws, name, needle):
    with pytest.raises(LawError) as refused:
        load_law(name)
    assert needle in str(refused.value)
    assert '\n' not in str(refused.value)
    with pytest.raises(DesignError, match='controller.law'):
        ControllerCore({**DEFAULTS, 'controller.law': name})


def test_controller_law_is_read_only_and_cannot_switch_at_contact():
    spec = next(s for s in CONTROLLER_NODE_SPECS if s.name == 'controller.law')
    assert spec.read_only and spec.default == 'sliding_mode'


def test_a_law_that_fails_during_a_run_is_held_and_counted(bad_laws):
    # Calls 7, 20, 33 of every 50 fail; 0.3 s at 1 ms is 301 control instants (300 answered).
    result = run_batch(load_scenario(CASE_A), ['controller.law=badlaws:Flaky',
                                               'validation.strict=false'], 0.3)
    run = result.run
    assert result.exit_code == 0
    faults_at = [k for k in range(300) if (k + 1) % 50 in (7, 20, 33)]
    assert list(np.flatnonzero(~np.isfinite(run.u))) == faults_at + [300]
    assert result.faults == {'non_finite_command': len(faults_at)}
    reference = run_batch(load_scenario(CASE_A), EXAMPLE_SETS[1::2], 0.3).run
    k = faults_at[0]
    np.testing.assert_array_equal(run.u[:k], reference.u[:k])
    # u is the hub acceleration: over a refused step the plant held the last valid command.
    step = run.t[1] - run.t[0]
    for k in faults_at:
        held = (run.theta_dot[k + 1] - run.theta_dot[k]) / step
        assert held == pytest.approx(run.u[k - 1], rel=1e-6, abs=1e-9)


# --- linear laws, bumpless helper ---------------------------------------------------------

def test_the_example_gain_row_gives_the_command_of_the_law():
    model = plant_model()
    design = HubImpedanceDesign(0.06, 2.1, 16.0, 0.9)
    law = HubImpedanceLaw(design)
    row = design.linear(model.n_modes).D
    rng = np.random.default_rng(7)
    for _ in range(10):
        theta, theta_dot, x, x_dot, f = rng.normal(size=5)
        q, q_dot = rng.normal(size=4), rng.normal(size=4)
        y = np.concatenate(([theta, theta_dot, x, x_dot, f], q, q_dot))
        u = law.command(Measurement(theta, theta_dot, q, q_dot, x, x_dot, f),
                        Desired(0.0, 0.0, 0.0))
        assert float(row @ y) == pytest.approx(u, rel=1e-12)


def test_the_linear_check_refuses_a_loop_without_feedback_and_accepts_hub_damping():
    model = plant_model()
    size = measurement_vector_size(model.n_modes)
    # u = 0: the hub is a double integrator, eigenvalue 1 of the sampled loop.
    with pytest.raises(DesignError, match='free-motion closed loop unstable'):
        check_linear_loop(LinearLaw.static(np.zeros(size)), model, 1e-3, ())
    # A hub PD (no force, no tip): the rigid poles inside, the flexible modes keep their
    # structural damping (radius just below 1).
    row = np.zeros(size)
    row[0], row[1] = -100.0, -20.0
    analysis, warnings = check_linear_loop(LinearLaw.static(row), model, 1e-3, (100.0,))
    assert warnings == [] and analysis.free_spectral_radius < 1.0
    # The same PD as a law with one state that does nothing (A = 0, C = 0) is the same loop.
    with_state = LinearLaw(np.zeros((1, 1)), np.zeros((1, size)), np.zeros(1), row)
    again, _ = check_linear_loop(with_state, model, 1e-3, (100.0,))
    assert again.spectral_radii == pytest.approx(analysis.spectral_radii, abs=1e-12)


@pytest.mark.parametrize('changes', [{}, {'impedance.stiffness': 8.0},
                                     {'design.modes': 3, 'reaching.alpha': 300.0},
                                     {'plant.modes': 3}])
def test_the_sliding_mode_linear_form_gives_the_spectral_radii_of_the_design_check(changes):
    # Two independent assemblies of the sampled loop: the design check's
    # (closed_loop.assemble_sampled_loop) and the generic one of any linear law.
    values = {**DEFAULTS, 'validation.strict': False, **changes}
    core = ControllerCore(values)
    model = modal_model(BeamParameters.from_values(values), values['plant.modes'])
    linear = SlidingModeLaw.linear_form(core.design, model)
    for result in core.analysis.closed_loop:
        phi = sampled_linear_loop(linear, model, result.contact_stiffness, 1e-3)
        assert float(np.max(np.abs(np.linalg.eigvals(phi)))) == pytest.approx(
            result.sampled_spectral_radius, rel=1e-12, abs=1e-12)
    assert SlidingModeLaw.linear_form(
        ControllerCore({**values, 'control.delay_steps': 1}).design, model) is None


def test_bumpless_state_matches_the_previous_command():
    xi = bumpless_state(3.0, 1.0, -4.0)
    assert 1.0 + -4.0 * xi == 3.0
    with pytest.raises(ValueError, match='bumpless transfer impossible'):
        bumpless_state(3.0, 1.0, 0.0, 'eta')


# --- the example law in every engine ------------------------------------------------------

def test_the_example_law_runs_in_batch_and_the_compiled_engine_falls_back(capfd):
    scenario = load_scenario(CASE_A)
    batch = run_batch(scenario, EXAMPLE_SETS[1::2], 0.3)
    assert batch.exit_code == 0 and batch.faults == {}
    assert np.all(np.isfinite(batch.run.u[:-1]))
    assert np.all(np.isnan(batch.run.s[:-1]))  # the law has no sliding variable
    fast = run_fast(scenario, EXAMPLE_SETS[1::2], 0.3)
    again = run_fast(scenario, EXAMPLE_SETS[1::2], 0.3)
    err = capfd.readouterr().err.strip().splitlines()
    assert err == [f'controller.law = {EXAMPLE}: the compiled engine runs only the built-in '
                   'laws (sliding_mode, collocated_pd, lqr_impedance); running the reference '
                   'engine']
    for result in (fast, again):
        for name in ('t', 'theta', 'q', 'x', 'force', 'u', 'tau'):
            np.testing.assert_array_equal(getattr(result.run, name),
                                          getattr(batch.run, name), err_msg=name)


def test_the_core_resets_a_law_with_the_first_measurement_only():
    values = {**DEFAULTS, 'controller.law': 'collocated_pd', 'validation.strict': False}
    core = ControllerCore(values)
    starts = []
    reset = core.law.reset
    core.law.reset = lambda start=None: (starts.append(start), reset(start))
    q = np.zeros(4)
    commands = [core.compute(0.09, 0.0, q, q, 0.0, 0.08, 0.05, 0.0, theta, 0.0)
                for theta in (0.1, 0.2, 0.3)]
    assert len(starts) == 1 and starts[0].theta == 0.1
    # The reference starts at the rigid tip l theta = 0.09 m at rest: the hub error is zero
    # and u is the reference's acceleration over l.
    x_r_ddot = -(2.1 * (0.0 - 0.05) + 16.0 * (0.09 - 0.08)) / 0.06
    assert commands[0] == pytest.approx(x_r_ddot / 0.9, rel=1e-12)


# --- the compiled form and the running states --------------------------------------------

RESUMED = {
    'sliding_mode': {},
    'sliding_mode delay 1': {'control.delay_steps': 1},
    'collocated_pd': {'controller.law': 'collocated_pd', 'validation.strict': False},
    'lqr_impedance': {'controller.law': 'lqr_impedance', 'validation.strict': False},
}


def _instants(count, seed=5):
    """Measurements and desired values of ``count`` control instants near contact."""
    rng = np.random.default_rng(seed)
    for k in range(count):
        q, q_dot = rng.normal(0, 1e-3, 4), rng.normal(0, 1e-2, 4)
        theta, theta_dot = 0.09 + rng.normal(0, 1e-3), rng.normal(0, 1e-2)
        measurement = Measurement(theta, theta_dot, q, q_dot, 0.08 + rng.normal(0, 1e-3),
                                  rng.normal(0, 1e-2), max(0.0, rng.normal(0.5, 0.5)))
        yield measurement, Desired(0.08 + 0.05e-3 * k, 0.05, 0.0)


def _compute(core, measurement, desired):
    m = measurement
    return core.compute(m.x, m.x_dot, m.q, m.q_dot, m.force, *desired, m.theta, m.theta_dot)


@pytest.mark.parametrize('name', list(RESUMED))
def test_a_resumed_law_is_the_law_that_computed_every_instant(name):
    """resume() after instants the law did not compute (the compiled engine computed them)
    leaves it where its own command would: the same states, outputs, bumpless switch and
    next commands, bit for bit."""
    values = {**DEFAULTS, **RESUMED[name]}
    own, resumed = ControllerCore(values), ControllerCore(values)
    instants = list(_instants(12))
    for measurement, desired in instants[:3]:  # both start alike (a reset from the first)
        assert _compute(own, measurement, desired) == _compute(resumed, measurement, desired)
    for measurement, desired in instants[3:8]:  # the compiled engine's stretch
        before = own.law.running_state()
        u = _compute(own, measurement, desired)
        last = CompiledInstant(measurement, desired, before, u, own.last_outputs())
    resumed.law.resume(own.law.running_state(), last)
    np.testing.assert_array_equal(resumed.law.running_state(), own.law.running_state())
    assert resumed.law.state() == own.law.state()
    changes = {'impedance.stiffness': 14.0, 'impedance.damping': 2.5}
    for core in (own, resumed):
        assert core.try_set(changes)[0]
    for measurement, desired in instants[8:]:
        assert _compute(resumed, measurement, desired) == _compute(own, measurement, desired)
        assert resumed.last_outputs() == own.last_outputs()
    np.testing.assert_array_equal(resumed.law.running_state(), own.law.running_state())


@pytest.mark.parametrize('name', BUILT_IN_LAWS)
def test_every_built_in_law_has_a_compiled_form_and_a_user_law_none(name):
    values = {**DEFAULTS, 'controller.law': name, 'validation.strict': False}
    law = ControllerCore(values).law
    form = law.compiled_form()
    assert form is not None and form.rows.ndim == 2 and form.rows.flags.c_contiguous
    assert form.gains.ndim == 1 and np.all(np.isfinite(form.gains))
    example = ControllerCore({**DEFAULTS, 'controller.law': EXAMPLE,
                              'validation.strict': False}).law
    assert example.compiled_form() is None
    with pytest.raises(NotImplementedError, match='no compiled form'):
        example.running_state()
