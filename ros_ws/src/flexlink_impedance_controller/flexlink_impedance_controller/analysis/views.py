"""What ``flexlink plot`` can draw and what ``flexlink watch`` shows by default (no numpy).

Apart from :mod:`.figures` and :mod:`.live_view`, which draw them, so that the ``flexlink``
parser (the choices and defaults of its ``--help``) is built without NumPy, matplotlib or the
bag readers.
"""

from flexlink_impedance_controller.runs.units import UNITS

__all__ = ['PLOT_SERIES', 'PLOT_MODES', 'plot_series_names', 'WINDOW_S']

#: Series of ``flexlink plot``: name -> (RunData quantity, y label, title).
PLOT_SERIES = {
    'tip': ('x', f'x [{UNITS["x"]}]', 'Tip position (x_d dashed, wall dotted)'),
    'force': ('force', f'f [{UNITS["force"]}]', 'Contact force'),
    'u': ('u', f'u [{UNITS["u"]}]', 'Hub command'),
    'theta': ('theta', f'theta [{UNITS["theta"]}]', 'Hub angle'),
    'theta_dot': ('theta_dot', f'theta_dot [{UNITS["theta_dot"]}]', 'Hub angular velocity'),
    's': ('s', f's [{UNITS["s"]}]', 'Sliding variable'),
    'eta': ('eta', f'eta [{UNITS["eta"]}]', 'Impedance integral'),
    'impedance_error': ('impedance_error', f'impedance error [{UNITS["impedance_error"]}]',
                        'Impedance error'),
}
#: Largest mode index ``flexlink plot`` names (q1 .. q4: the plant's default modes).
PLOT_MODES = 4


def plot_series_names() -> tuple:
    """Every series name ``flexlink plot --series`` accepts, in the order listed."""
    return tuple(PLOT_SERIES) + tuple(f'q{i}' for i in range(1, PLOT_MODES + 1))


#: Simulated time ``flexlink watch`` shows [s].
WINDOW_S = 5.0
