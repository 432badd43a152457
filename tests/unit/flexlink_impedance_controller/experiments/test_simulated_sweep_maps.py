"""Tests of experiments.simulated_sweep_maps: the CSV table, the maps and the linear boundary
of a full-scenario sweep, on hand-written records (no run)."""

import csv

import numpy as np
import pytest

from support.scenario_files import SCENARIO_DIR
from flexlink_impedance_controller.experiments.simulated_sweep import parse_axis, SimSweep
from flexlink_impedance_controller.experiments.simulated_sweep_maps import (
    CSV_KEYS, linear_boundary, maps_figure, STABILITY_LEVELS, write_points_csv)
from flexlink_impedance_controller.scenario.schema import load_scenario


@pytest.fixture(scope='module')
def scenario():
    return load_scenario(SCENARIO_DIR / 'case_a.yaml')


def test_simulated_sweep_maps_have_units_a_verdict_legend_and_refused_points(scenario):
    sweep = SimSweep(scenario, [parse_axis('wall.stiffness=100:400:log'),
                                parse_axis('impedance.damping=0.5:2')], 4, 1.0)
    records = {
        0: {'status': 'refused', 'reason': 'design refused'},
        1: {'status': 'ok', 'separations': 2, 'peak_force_n': 0.4, 'settling_time_s': None,
            'stability': 'limit cycle'},
        2: {'status': 'ok', 'separations': 0, 'peak_force_n': 0.3, 'settling_time_s': 0.8,
            'stability': 'stable'},
        3: {'status': 'ok', 'separations': 0, 'peak_force_n': 0.2, 'settling_time_s': 0.5,
            'stability': 'stable'},
    }
    figure = maps_figure(sweep, records)
    panels = [axis for axis in figure.axes if axis.get_title()]
    assert len(panels) == 4
    for axis in panels:
        assert axis.get_xlabel() == 'wall.stiffness [N/m]'
        assert axis.get_ylabel() == 'impedance.damping [N s/m]'
        assert 'refused (no run)' in [t.get_text() for t in axis.get_legend().get_texts()]
    verdict = panels[3]
    labels = [t.get_text() for t in verdict.get_legend().get_texts()]
    assert labels[:2] == ['stable', 'limit cycle'] and set(labels[:2]) <= set(STABILITY_LEVELS)
    bars = [axis.get_ylabel() for axis in figure.axes if not axis.get_title()]
    # A colour bar per continuous panel, each with its unit; none for the verdicts.
    assert bars == ['separations after the first contact [count]', 'peak contact force [N]',
                    'force settling time (5 %) [s]']
    settling = panels[2]
    assert 'ran, no value' in [t.get_text() for t in settling.get_legend().get_texts()]


def test_points_csv_has_one_row_per_point_in_index_order(scenario, tmp_path):
    sweep = SimSweep(scenario, [parse_axis('wall.stiffness=100:400')], 2, 1.0)
    records = {
        1: {'parameters': {'wall.stiffness': 400.0}, 'status': 'ok', 'exit_code': 0,
            'separations': 3, 'stable': False, 'settled': True, 'final_force_n': 0.1 + 0.2,
            'linear_spectral_radius': 0.999, 'reason': 'said "done"'},
        0: {'parameters': {'wall.stiffness': 100.0}, 'status': 'refused', 'reason': None},
    }
    path = tmp_path / 'points.csv'
    write_points_csv(sweep, records, path)
    rows = list(csv.reader(path.read_text().splitlines()))
    assert rows[0] == ['index', 'wall.stiffness', *CSV_KEYS]
    assert [row[0] for row in rows[1:]] == ['0', '1']
    refused = dict(zip(rows[0], rows[1]))
    assert refused['wall.stiffness'] == '100.0' and refused['status'] == 'refused'
    assert refused['reason'] == '' and refused['separations'] == ''  # None: an empty cell
    ran = dict(zip(rows[0], rows[2]))
    assert ran['stable'] == '0' and ran['settled'] == '1'  # booleans as 0 / 1
    assert ran['final_force_n'] == repr(0.1 + 0.2)  # the double in full
    assert ran['reason'] == "said 'done'"  # quoted, its own quotes made single


def test_linear_boundary_lays_the_radii_on_the_first_two_axes(scenario):
    sweep = SimSweep(scenario, [parse_axis('wall.stiffness=100:400'),
                                parse_axis('impedance.stiffness=10:20')], 4, 1.0)
    # Index i + m j: i along the first axis, j along the second; a refused point keeps its
    # radius, a point without one (or not computed) is NaN.
    records = {0: {'status': 'ok', 'linear_spectral_radius': 0.5},
               1: {'status': 'refused', 'linear_spectral_radius': 1.2},
               2: {'status': 'ok', 'linear_spectral_radius': None}}
    plane = linear_boundary(sweep, records)
    np.testing.assert_array_equal(plane, [[0.5, 1.2], [np.nan, np.nan]])
    # No radius anywhere (a wall damper), one axis, or an axis the radius does not follow:
    assert linear_boundary(sweep, {0: {'status': 'ok', 'linear_spectral_radius': None}}) is None
    one = SimSweep(scenario, [parse_axis('wall.stiffness=100:400')], 2, 1.0)
    assert linear_boundary(one, records) is None
    other = SimSweep(scenario, [parse_axis('wall.damping=0.1:1'),
                                parse_axis('wall.stiffness=100:400')], 4, 1.0)
    assert linear_boundary(other, records) is None
