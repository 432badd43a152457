"""Figures a reader understands: units, scenario names, gaps as gaps, colour scales and legends.

Each test reads the drawn data back from the matplotlib artists (Agg canvas, no display).
"""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from flexlink_impedance_controller.runs.reference_engine import run_batch
from flexlink_impedance_controller.analysis.figures import (
    draw_series, FIGURE_QUANTITIES, with_gaps)
from flexlink_impedance_controller.scenario.schema import load_scenario
from flexlink_impedance_controller.experiments.stability_map import (
    growth_rate, map_figure, MARK_STYLES, rate_norm, SweepResult)

SCENARIOS = Path(__file__).resolve().parents[4] / 'scenarios'


@pytest.fixture(scope='module')
def gapped_run():
    """0.3 s of case (a) with the steps of 0.1 to 0.15 s missing (as a repaired bag has)."""
    run = run_batch(load_scenario(SCENARIOS / 'case_a.yaml'), duration=0.3).run
    keep = np.r_[0:100, 151:run.t.size]
    fields = {f.name: getattr(run, f.name) for f in dataclasses.fields(run)}
    fields = {name: value[keep] if isinstance(value, np.ndarray) else value
              for name, value in fields.items()}
    fields['metadata'] = dict(run.metadata, gaps=[(float(run.t[99]), float(run.t[151]))])
    return type(run)(**fields)


def test_with_gaps_puts_one_nan_inside_each_gap_and_none_at_the_ends():
    t = np.array([0.0, 1.0, 2.0, 5.0, 6.0, 9.0])
    y = np.arange(6.0)
    t_out, y_out = with_gaps(t, y, [(2.0, 5.0), (6.0, 9.0), (9.0, 12.0), (-1.0, 0.0)])
    # (9, 12) is a lost tail, (-1, 0) a lost head: nothing to break there.
    np.testing.assert_array_equal(t_out, [0.0, 1.0, 2.0, 3.5, 5.0, 6.0, 7.5, 9.0])
    np.testing.assert_array_equal(np.isnan(y_out), [0, 0, 0, 1, 0, 0, 1, 0])
    np.testing.assert_array_equal(y_out[~np.isnan(y_out)], y)
    assert with_gaps(t, y, [])[0] is not None and np.array_equal(with_gaps(t, y, [])[1], y)


def test_run_figure_breaks_its_lines_at_a_gap_and_names_the_scenario(gapped_run):
    figure = draw_series(gapped_run, ('tip', 'force', 'q1', 'u'), 'a run')
    assert figure.get_suptitle() == 'a run: case_a'
    tip, force, q1, u = figure.axes[:4]
    for axis, series in zip((tip, force, q1, u), ('x', 'force', 'q_1', 'u')):
        y = axis.lines[0].get_ydata()
        x = axis.lines[0].get_xdata()
        # one break, at the gap (u has no command answering the last state: NaN there)
        assert np.isnan(y).sum() == np.isnan(gapped_run.series(series)).sum() + 1
        assert 0.1 < x[np.isnan(y)][0] < 0.15
        assert 'no data' in axis.get_legend_handles_labels()[1]
    assert np.isnan(tip.lines[1].get_ydata()).sum() == np.isnan(gapped_run.x_d).sum() + 1
    assert q1.get_ylabel() == 'q_1 [m kg^0.5]'
    assert u.get_ylabel() == 'u [rad/s^2]'
    assert all('[modal]' not in label for _, label, _, _ in FIGURE_QUANTITIES)


def test_draw_series_refuses_a_mode_the_run_does_not_have(gapped_run):
    one_mode = dataclasses.replace(gapped_run, q=gapped_run.q[:, :1],
                                   q_dot=gapped_run.q_dot[:, :1])
    with pytest.raises(KeyError, match='1 modes'):
        draw_series(one_mode, ('tip', 'q2'))


def _sweep_result():
    """A 3 x 3 map, two walls: stable points decaying at 0.01 to 0.05 1/s, unstable growing
    at 1 to 200 1/s, one refused design."""
    T = 1e-3
    rates = np.array([[[-0.05, -0.02, 5.0], [-0.01, 1.0, 50.0], [-0.03, 100.0, 200.0]],
                      [[-0.04, -0.05, np.nan], [-0.02, -0.01, 3.0], [2.0, 80.0, 150.0]]])
    radius = np.exp(rates * T)
    return SweepResult(axes='poles', first=np.array([-30.0, -20.0, -10.0]),
                       second=np.array([-30.0, -20.0, -10.0]), stiffnesses=(0.0, 1000.0),
                       mass=0.06, radius=radius, free_radius=radius[0],
                       refused={(0, 2): 'refused'}, control_period=T), rates


def test_stability_map_colours_span_the_stable_range_centred_on_zero():
    result, rates = _sweep_result()
    np.testing.assert_allclose(growth_rate(result)[np.isfinite(rates)],
                               rates[np.isfinite(rates)], rtol=1e-9)
    norm = rate_norm(rates[0])
    assert norm.vcenter == 0.0
    negative = rates[0][rates[0] < 0]
    assert norm.vmin == pytest.approx(np.percentile(negative, 2.0))
    assert norm.vmax == pytest.approx(np.median(rates[0][rates[0] > 0]))
    # The slowest stable point (-0.01 1/s) is clearly blue, the fastest at the blue end; the
    # old symmetric +/- 20 1/s scale put both within 0.002 of the white centre.
    assert norm(-0.01) < 0.45 and norm(-0.05) <= 0.01
    assert norm(1.0) > 0.5
    only_stable = rate_norm(np.array([-0.2, -0.1, np.nan]))
    assert only_stable.vmin < 0.0 < only_stable.vmax


def test_stability_map_marks_are_told_apart_and_refused_points_named():
    result, _ = _sweep_result()
    figure = map_figure(result, [(-20.0, -20.0, 'paper contact'), (-10.0, -30.0, 'paper free')])
    free, contact = figure.axes[:2]  # the panels, then their colour bars
    for axis in (free, contact):
        labels = [text.get_text() for text in axis.get_legend().get_texts()]
        assert 'paper contact' in labels and 'paper free' in labels
        marks = [line for line in axis.lines if line.get_label().startswith('paper')]
        assert len({(line.get_marker(), line.get_color()) for line in marks}) == 2
        mesh = axis.collections[0]
        assert mesh.norm.vcenter == 0.0 and mesh.norm.vmin < 0.0
    assert [m for m, _ in MARK_STYLES[:2]] == ['*', 'D']
    assert 'design refused' in [t.get_text() for t in contact.get_legend().get_texts()]
    assert 'design refused' not in [t.get_text() for t in free.get_legend().get_texts()]
    assert free.get_xlabel() == 'pole p1 [rad/s]'
