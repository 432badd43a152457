"""The experiments' defaults (``experiments/defaults.py``) are ones their modules accept."""

import pytest

from flexlink_plant.params import BEAM_SPECS
from flexlink_impedance_controller.cli.design import check_wall_stiffness
from flexlink_impedance_controller.experiments import defaults
from flexlink_impedance_controller.experiments.simulated_sweep import parse_axis
from flexlink_impedance_controller.experiments.stability_map import _grid_axes, impedance_of


def test_every_parametrisation_has_its_default_ranges():
    assert defaults.AXES == ('poles', 'kc')
    assert sorted(defaults.DEFAULT_RANGES) == sorted(defaults.AXES)
    assert [axes.value for axes in defaults.ImpedanceAxes] == list(defaults.AXES)


@pytest.mark.parametrize('axes', defaults.AXES)
def test_the_default_grid_is_one_the_map_builds(axes):
    first, second = _grid_axes(axes, defaults.DEFAULT_POINTS, len(defaults.DEFAULT_STIFFNESSES))
    # 10,000 points over 4 walls: 50 x 50 impedances, within the default ranges.
    assert first.size * second.size * len(defaults.DEFAULT_STIFFNESSES) == defaults.DEFAULT_POINTS
    (low1, high1), (low2, high2) = defaults.DEFAULT_RANGES[axes]
    assert low1 <= first.min() and first.max() <= high1
    assert low2 <= second.min() and second.max() <= high2
    M, C, K = impedance_of(axes, float(first[0]), float(second[0]), 0.06)
    assert M == 0.06 and C > 0 and K > 0  # a passive target impedance


def test_the_default_walls_are_valid_stiffnesses():
    assert defaults.DEFAULT_STIFFNESSES[0] == 0.0  # free motion first
    for k in defaults.DEFAULT_STIFFNESSES:
        assert check_wall_stiffness(k) == k
    for k in defaults.EXTRA_WALLS:
        assert check_wall_stiffness(k, '--wall', positive=True) == k


def test_the_default_sweep_axes_parse():
    axes = [parse_axis(text) for text in defaults.DEFAULT_AXES]
    assert [axis.name for axis in axes] == ['wall.stiffness', 'impedance.stiffness']


def test_the_default_variations_are_beam_parameters():
    names = {spec.name for spec in BEAM_SPECS}
    for name, fraction in defaults.DEFAULT_VARY:
        assert name in names and 0.0 < fraction < 1.0
    assert defaults.DEFAULT_MAX_IMPEDANCE_ERROR > 0
