"""What ``flexlink plot`` draws and ``flexlink watch`` shows (``analysis/views.py``)."""

import dataclasses
import inspect

from flexlink_impedance_controller.analysis.live_view import LiveView
from flexlink_impedance_controller.analysis.views import (
    PLOT_MODES, PLOT_SERIES, plot_series_names, WINDOW_S)
from flexlink_impedance_controller.runs.data import RunData
from flexlink_impedance_controller.runs.units import UNITS


def test_every_plot_series_is_a_run_quantity_with_its_unit():
    fields = {field.name for field in dataclasses.fields(RunData)}
    for name, (quantity, label, title) in PLOT_SERIES.items():
        assert quantity in fields, name
        assert label.endswith(f'[{UNITS[quantity]}]') and title, name


def test_the_names_are_the_series_then_the_modes():
    names = plot_series_names()
    assert names[:len(PLOT_SERIES)] == tuple(PLOT_SERIES)
    assert names[len(PLOT_SERIES):] == ('q1', 'q2', 'q3', 'q4') and PLOT_MODES == 4
    assert len(set(names)) == len(names)


def test_the_watch_window_is_the_live_views_default():
    default = inspect.signature(LiveView).parameters['window_s'].default
    assert default == WINDOW_S == 5.0
