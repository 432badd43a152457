"""Tests of the stability map (``flexlink sweep``)."""

import math

import pytest

from support.closed_loop_sim import deviation_growth
from flexlink_impedance_controller.cli.main import main
from flexlink_impedance_controller.design.closed_loop import analyze_design
from flexlink_impedance_controller.design.surface import design_surface
from flexlink_impedance_controller.design.settings import ControllerSettings
from flexlink_impedance_controller.experiments.stability_map import (
    _grid_axes, impedance_of, SweepEvaluator)
from flexlink_plant.model import ModalModel, PAPER_BEAM

SETTINGS = ControllerSettings.defaults(impedance_damping=1.8, impedance_stiffness=12.5)
STIFFNESSES = (0.0, 100.0, 1000.0, 10000.0)


@pytest.fixture(scope='module')
def evaluator():
    return SweepEvaluator(PAPER_BEAM, SETTINGS, 4, STIFFNESSES)


def poles_settings(p1, p2):
    M, C, K = impedance_of('poles', p1, p2, 0.06)
    return SETTINGS.replace(impedance_mass=M, impedance_damping=C, impedance_stiffness=K)


@pytest.mark.parametrize('p1, p2', [(-10.9, -19.1), (-30.0, -30.0), (-5.0, -60.0)])
def test_map_points_equal_the_design_analysis(evaluator, p1, p2):
    settings = poles_settings(p1, p2)
    analysis = analyze_design(design_surface(PAPER_BEAM, settings), ModalModel(PAPER_BEAM, 4),
                              STIFFNESSES[1:])
    free, radii, reason = evaluator.spectral_radii(
        settings.impedance_mass, settings.impedance_damping, settings.impedance_stiffness)
    assert reason == ''
    assert free == pytest.approx(analysis.free.sampled_spectral_radius, abs=1e-12)
    expected = [r.sampled_spectral_radius for r in analysis.closed_loop[1:]]
    assert radii[1:] == pytest.approx(expected, abs=1e-12)
    assert radii[0] == pytest.approx(free, abs=1e-12)


@pytest.mark.parametrize('p1, p2, k_e, decades', [
    (-30.0, -30.0, 1000.0, 3), (-5.0, -8.0, 100.0, 3), (-40.0, -80.0, 0.0, 3),
    (-10.9, -19.1, 1000.0, 1)])
def test_map_verdict_agrees_with_the_plant_and_the_law_stepped_in_time(
        evaluator, p1, p2, k_e, decades):
    # The real plant (exact stepping, unilateral wall) and the real law, at rest in contact
    # and pushed off it: the deviation grows or decays as the map's spectral radius says.
    settings = poles_settings(p1, p2)
    _, radii, _ = evaluator.spectral_radii(
        settings.impedance_mass, settings.impedance_damping, settings.impedance_stiffness)
    radius = radii[STIFFNESSES.index(k_e)]
    assert abs(radius - 1.0) > 1e-4  # a clear verdict either way
    steps = int(math.ceil(decades * math.log(10.0) / abs(math.log(radius))))
    every = max(1, steps // 20)
    growth, regime_kept, linear = deviation_growth(
        design_surface(PAPER_BEAM, settings), ModalModel(PAPER_BEAM, 4), k_e, steps, every)
    assert regime_kept and linear  # the conditions the linear map speaks about
    if radius < 1.0:
        assert growth[-1] < 0.1
    else:
        assert growth[-1] > 10.0
        # per-step growth over the second half: the dominant eigenvalue's modulus
        half = len(growth) // 2
        rate = math.log(growth[-1] / growth[half]) / ((len(growth) - 1 - half) * every)
        assert rate == pytest.approx(math.log(radius), rel=0.15)


def test_paper_contact_gains_are_unstable_only_against_the_stiffest_wall(evaluator):
    free, radii, _ = evaluator.spectral_radii(0.06, 1.8, 12.5)
    assert free < 1.0 and radii[1] < 1.0 and radii[2] < 1.0
    assert radii[3] > 1.0


def test_grid_axes_validates_its_input():
    first, second = _grid_axes('poles', 100, 4, ((-20.0, -1.0), (-10.0, -2.0)))
    assert first.size == second.size == 5
    assert first[0] == -20.0 and second[-1] == -2.0
    with pytest.raises(ValueError, match='poles must be < 0'):
        _grid_axes('poles', 100, 4, ((-20.0, 1.0), (-10.0, -2.0)))
    with pytest.raises(ValueError, match='axes'):
        _grid_axes('zeros', 100, 4)
    with pytest.raises(ValueError, match='fewer than 2'):
        _grid_axes('kc', 10, 4)


def test_cli_refuses_bad_input(tmp_path, capsys):
    assert main(['sweep', '--range', '-40', '5', '--output', str(tmp_path)]) == 2
    assert 'poles must be < 0' in capsys.readouterr().err
    assert main(['sweep', '--contact-stiffness', '-1', '--output', str(tmp_path)]) == 2
