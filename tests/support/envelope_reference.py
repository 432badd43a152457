"""A second estimator of envelope growth, for the tests of the verdicts.

:func:`damped_sine_rate` fits ``y = c0 + c1 t + c2 t^2 + A e^(g t) sin(w t + p)`` by non-linear
least squares (scipy's ``curve_fit``) and returns g: no extrema, no moving averages, no
log-linear fit, nothing shared with :mod:`flexlink_impedance_controller.analysis.verdicts`.
"""

import numpy as np
from scipy.optimize import curve_fit


def damped_sine_rate(t, y, frequency_hz):
    """Growth rate g [1/s] of the best fit (of four starting phases) of a damped sinusoid on
    a quadratic drift, started at ``frequency_hz`` with no growth."""
    def model(t, c0, c1, c2, a, g, w, p):
        s = t - t[0]
        return c0 + c1 * s + c2 * s ** 2 + a * np.exp(g * s) * np.sin(w * s + p)
    best = None
    for phase in (0.0, 1.5, 3.0, 4.5):
        guess = [y.mean(), 0.0, 0.0, np.ptp(y) / 2, 0.0, 2 * np.pi * frequency_hz, phase]
        try:
            values, _ = curve_fit(model, t, y, p0=guess, maxfev=20000)
        except RuntimeError:
            continue
        cost = float(np.sum((model(t, *values) - y) ** 2))
        if best is None or cost < best[0]:
            best = (cost, values)
    return float(best[1][4])
