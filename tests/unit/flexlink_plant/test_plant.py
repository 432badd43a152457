"""Exact stepping of the plant against independent references and conservation laws."""

import copy
import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from flexlink_plant.model import ModalModel, PAPER_BEAM
from flexlink_plant.contact import CONTACT, WallParameters
from flexlink_plant.plant import FlexiblePlant, PlantDiverged


def reference_rhs(model, wall):
    """Right-hand side written from the equations of ``docs/plant.md`` ("The link"), not from
    the plant code."""
    n = model.n_modes
    length = model.beam.length

    def rhs(t, z, u, in_contact):
        theta, q = z[0], z[1:n + 1]
        theta_dot, q_dot = z[n + 1], z[n + 2:]
        x = length * theta + model.phi_tip @ q
        x_dot = length * theta_dot + model.phi_tip @ q_dot
        force = 0.0
        if in_contact:
            force = wall.stiffness * (x - wall.position) + wall.damping * x_dot
        q_ddot = (-model.b * u - model.phi_tip * force - model.omega ** 2 * q
                  - 2 * model.zeta * model.omega * q_dot)
        return np.concatenate(([theta_dot], q_dot, [u], q_ddot))
    return rhs


def reference_run(model, wall, z0, commands, step):
    """solve_ivp (DOP853, tight tolerances) with contact events, step by step."""
    rhs = reference_rhs(model, wall)
    n = model.n_modes
    hx = np.concatenate(([model.beam.length], model.phi_tip, np.zeros(n + 1)))
    hv = np.concatenate((np.zeros(n + 1), [model.beam.length], model.phi_tip))

    def penetration(t, z, u, c):
        return hx @ z - wall.position

    def force(t, z, u, c):
        return wall.stiffness * (hx @ z - wall.position) + wall.damping * (hv @ z)

    in_contact = False
    z = np.array(z0, dtype=float)
    states, events = [z.copy()], []
    for k, u in enumerate(commands):
        t, t_end = k * step, (k + 1) * step
        while t < t_end - 1e-15:
            if in_contact:
                event = force
                event.direction = -1
            else:
                event = penetration
                event.direction = 1
            event.terminal = True
            solution = solve_ivp(rhs, (t, t_end), z, method='DOP853', rtol=1e-13, atol=1e-15,
                                 args=(u, in_contact), events=event)
            z = solution.y[:, -1]
            t = solution.t[-1]
            if solution.status == 1:
                t = solution.t_events[0][0]
                z = solution.y_events[0][0]
                in_contact = not in_contact
                events.append(t)
                # Step off the event so the restarted solver does not find it again.
                nudge = solve_ivp(rhs, (t, t + 1e-12), z, method='DOP853', rtol=1e-13,
                                  atol=1e-15, args=(u, in_contact))
                z, t = nudge.y[:, -1], t + 1e-12
        states.append(z.copy())
    return np.array(states), events


def test_stepping_matches_independent_integrator_over_several_contacts():
    model = ModalModel(PAPER_BEAM, 4)
    wall = WallParameters.defaults(position=0.16, stiffness=1000.0, damping=0.5)
    step = 1e-3
    plant = FlexiblePlant(model, wall, step)
    q0 = np.zeros(4)
    q0[0] = -0.01 / model.phi_tip[0]
    q0[1] = 0.002 / model.phi_tip[1]
    # Rigid-body tip position 1 mm behind the wall surface, the link bent away from it.
    plant.reset(0.161 - 0.008, q=q0)
    steps = 2000
    time = np.arange(steps) * step
    commands = 0.3 * np.sin(2 * math.pi * 3.0 * time) + 0.05 * np.sign(np.sin(37.0 * time))
    states = [plant.state]
    for u in commands:
        plant.step(float(u))
        states.append(plant.state)
    states = np.array(states)
    reference, reference_events = reference_run(model, wall, states[0], commands, step)
    contacts = [t for t, regime in plant.contact_events if regime == CONTACT]
    assert len(contacts) >= 3, 'the test trajectory should touch the wall several times'
    scale = np.max(np.abs(reference), axis=0)
    error = np.max(np.abs(states - reference) / scale)
    assert error < 1e-7
    # The contact instants are located inside the step, to well below 1e-9 s.
    event_times = [t for t, _ in plant.contact_events]
    assert len(event_times) == len(reference_events)
    np.testing.assert_allclose(event_times, reference_events, atol=1e-9)


@pytest.mark.parametrize('step', [1e-4, 1e-3, 3.7e-3, 1e-2])
def test_energy_is_conserved_through_contacts(step):
    beam = dataclasses.replace(PAPER_BEAM, damping=0.0)
    model = ModalModel(beam, 4)
    plant = FlexiblePlant(model, WallParameters.defaults(position=0.16, stiffness=1000.0), step)
    q0 = np.zeros(4)
    q0[0] = -0.01 / model.phi_tip[0]
    q0[1] = 0.002 / model.phi_tip[1]
    plant.reset(0.161 - 0.008, q=q0)  # hub at rest, link bent, released against the wall
    energy0 = plant.energy()
    worst = 0.0
    while plant.step_index * step < 5.0:
        plant.step(0.0)
        worst = max(worst, abs(plant.energy() - energy0) / energy0)
    contacts = sum(1 for _, regime in plant.contact_events if regime == CONTACT)
    assert contacts >= 10
    assert worst < 1e-8


def test_force_is_never_negative_with_a_wall_damper():
    model = ModalModel(PAPER_BEAM, 4)
    plant = FlexiblePlant(model, WallParameters.defaults(position=0.08, stiffness=300.0,
                                                         damping=5.0), 1e-3)
    plant.reset(0.095)
    forces = []
    for k in range(2000):
        plant.step(0.0)
        forces.append(plant.sample().force)
    assert min(forces) >= 0.0
    assert max(forces) > 0.0
    assert any(regime != CONTACT for _, regime in plant.contact_events)


def test_disabled_wall_exerts_no_force_and_wall_changes_apply():
    model = ModalModel(PAPER_BEAM, 2)
    plant = FlexiblePlant(model, WallParameters.defaults(position=0.0, enabled=False), 1e-3)
    plant.reset(0.1)
    assert plant.sample().force == 0.0 and not plant.in_contact
    plant.set_wall(WallParameters.defaults(position=0.0, stiffness=50.0))
    assert plant.in_contact
    assert plant.sample().force == pytest.approx(50.0 * 0.1)


def test_rigid_link_is_a_double_integrator():
    model = ModalModel(PAPER_BEAM, 0)
    plant = FlexiblePlant(model, WallParameters.defaults(enabled=False), 1e-3)
    plant.reset(0.0)
    for _ in range(1000):
        plant.step(2.0)
    sample = plant.sample()
    assert sample.theta == pytest.approx(1.0, rel=1e-12)
    assert sample.theta_dot == pytest.approx(2.0, rel=1e-12)
    assert sample.tau == pytest.approx(PAPER_BEAM.total_inertia * 2.0)


def test_run_torques_equal_the_sampled_torques_bit_for_bit():
    """hub_torques over a run gives the very bits sample() published at each step."""
    plant = FlexiblePlant(ModalModel(PAPER_BEAM, 4),
                          WallParameters.defaults(position=0.1, stiffness=500.0), 1e-3)
    plant.reset(0.09, theta_dot=0.5)
    rng = np.random.default_rng(3)
    states, commands, forces, published = [], [], [], []
    for _ in range(300):
        command = float(rng.normal(0.0, 20.0))
        plant.step(command)
        sample = plant.sample()
        states.append(plant.state)
        commands.append(command)
        forces.append(sample.force)
        published.append(sample.tau)
    assert any(forces) and not all(forces)  # both regimes on the way
    torques = plant.hub_torques(np.array(states), commands, forces)
    assert torques.tolist() == published
    # and the value is the torque of the modal equations (docs/plant.md, 'Hub torque')
    model = plant.model
    n = model.n_modes
    z = np.array(states)
    q, q_dot = z[:, 1:n + 1], z[:, n + 2:]
    q_ddot = (-(model.omega ** 2) * q - 2.0 * model.zeta * model.omega * q_dot
              - np.outer(commands, model.b) - np.outer(forces, model.phi_tip))
    expected = (model.beam.total_inertia * np.array(commands) + q_ddot @ model.b
                + model.beam.length * np.array(forces))
    assert np.allclose(torques, expected, rtol=1e-9, atol=1e-9)


def test_bad_commands_leave_the_state_untouched():
    plant = FlexiblePlant(ModalModel(PAPER_BEAM, 2), WallParameters.defaults(), 1e-3)
    plant.reset(0.08)
    before = plant.state
    for bad in (math.nan, math.inf):
        with pytest.raises(ValueError, match='finite'):
            plant.step(bad)
    with pytest.raises(TypeError):
        plant.step('1.0')
    np.testing.assert_array_equal(plant.state, before)
    assert plant.step_index == 0


def test_divergence_stops_the_plant():
    plant = FlexiblePlant(ModalModel(PAPER_BEAM, 2), WallParameters.defaults(enabled=False), 1e-3,
                          state_bound=1.0)
    plant.reset(0.0)
    with pytest.raises(PlantDiverged, match='bound'):
        for _ in range(10000):
            plant.step(1e3)
    last_good = plant.state
    with pytest.raises(PlantDiverged):
        plant.step(0.0)
    np.testing.assert_array_equal(plant.state, last_good)


@pytest.mark.parametrize('step', [0.0, -1e-3, 1.5e-10, math.nan])
def test_bad_steps_are_refused(step):
    with pytest.raises(ValueError, match='step'):
        FlexiblePlant(ModalModel(PAPER_BEAM, 1), WallParameters.defaults(), step)


def test_the_stepping_interface_gives_the_steps_own_numbers_and_resumes_a_state():
    """stepping_data's products are step()'s; resume() continues exactly from a given w."""
    from flexlink_plant.contact import FREE
    wall = WallParameters.defaults(position=0.16, stiffness=5000.0)
    plant = FlexiblePlant(ModalModel(PAPER_BEAM, 4), wall, 1e-3)
    plant.reset(0.1, theta_dot=0.3)
    data = plant.stepping_data()
    assert data.wall_active and plant.regime == FREE
    w = plant.augmented_state
    w[plant.n_states] = 2.0
    expected = data.stacked[FREE] @ w
    size = plant.n_states + 2
    twin = FlexiblePlant(ModalModel(PAPER_BEAM, 4), wall, 1e-3)
    twin.resume(plant.augmented_state, plant.regime, plant.step_index, plant.last_command)
    plant.step(2.0)
    np.testing.assert_array_equal(plant.augmented_state, expected[:size])
    twin.step(2.0)
    np.testing.assert_array_equal(twin.augmented_state, plant.augmented_state)
    assert twin.step_index == plant.step_index == 1 and twin.last_command == 2.0
    copy = plant.augmented_state
    copy[0] = 99.0  # a copy: the plant's state is not changed through it
    assert plant.state[0] != 99.0
    with pytest.raises(ValueError, match=r'w must have shape \(12,\), found \(3,\)'):
        twin.resume(np.zeros(3), FREE, 0, 0.0)
    off = FlexiblePlant(ModalModel(PAPER_BEAM, 4), WallParameters.defaults(enabled=False))
    assert not off.stepping_data().wall_active
    assert not off.stepping_data().levels[0].any()


def test_a_copy_steps_as_a_deep_copy_and_leaves_the_original_alone():
    model = ModalModel(PAPER_BEAM, 4)
    plant = FlexiblePlant(model, WallParameters.defaults(position=0.16, stiffness=1000.0), 1e-3)
    plant.reset(0.155)
    for _ in range(50):
        plant.step(0.5)  # towards the wall: contact events on the original's record
    original_state, original_events = plant.augmented_state, list(plant.contact_events)
    twin, deep = plant.copy(), copy.deepcopy(plant)
    for k in range(400):
        u = 0.8 * math.sin(0.05 * k)
        twin.step(u)
        deep.step(u)
    assert len(twin.contact_events) > len(original_events)
    assert np.array_equal(twin.augmented_state, deep.augmented_state)
    assert twin.contact_events == deep.contact_events and twin.regime == deep.regime
    assert np.array_equal(plant.augmented_state, original_state)
    assert plant.contact_events == original_events
    twin.set_wall(WallParameters.defaults(position=0.2, stiffness=10.0))
    assert plant.wall.stiffness == 1000.0
    assert np.array_equal(plant.stepping_data().stacked[1], deep.stepping_data().stacked[1])
