"""The numbers the paper talks about, measured on one run (no rclpy).

:func:`summarize` reduces a :class:`~.rundata.RunData` to contact time, separations,
steady-state penetration and force against the prediction of eqs. 69-71, tracking error,
vibration decay and a stability verdict; the keys are documented in ``docs/scenarios.md``.
:func:`comparison_numbers` picks the few of them that runs are compared by, side by side.
"""

import math

import numpy as np

from .rundata import contact_setup, RunData

__all__ = ['summarize', 'comparison_numbers', 'FINAL_FRACTION', 'SETTLE_TOLERANCE',
           'TRACKING_SKIP_S', 'VIBRATION_WINDOW_S', 'GROWTH_RATE_PER_S']

#: Fraction of the run (at its end) over which final values are averaged.
FINAL_FRACTION = 0.1
#: Peak-to-peak over the final window, relative to the mean, below which a run is settled.
SETTLE_TOLERANCE = 0.02
#: Start-up time excluded from the free-phase tracking RMS [s].
TRACKING_SKIP_S = 0.2
#: Window at the start and end of contact for the vibration peak-to-peak ratio [s].
VIBRATION_WINDOW_S = 0.5
#: Fitted q_1 envelope growth rate [1/s] above which a run counts as unstable.
GROWTH_RATE_PER_S = 0.1


def _final_slice(n, fraction):
    count = max(1, int(math.ceil(fraction * n)))
    return slice(n - count, n)


def _finite_or_none(value):
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def _truthy(value):
    if isinstance(value, str):
        return value.strip().lower() in ('true', '1', 'yes')
    return bool(value)


def _detected_time(events):
    times = [float(e['time_s']) for e in events
             if str(e.get('what', '')).startswith('contact') and _truthy(e.get('accepted', True))
             and e.get('time_s') is not None]
    return min(times) if times else None


def _exp_decay_rate(t, y):
    """Decay rate [1/s] of the envelope of ``y`` by a log-linear fit of its |peaks|.

    Returns ``(rate, points used)``; rate is negative for growth and NaN when fewer than
    three usable points exist.
    """
    magnitude = np.abs(y)
    interior = np.arange(1, magnitude.size - 1)
    peaks = interior[(magnitude[1:-1] >= magnitude[:-2]) & (magnitude[1:-1] > magnitude[2:])]
    if peaks.size < 3:  # not oscillating: fit the magnitude itself
        peaks = np.arange(magnitude.size)
    values = magnitude[peaks]
    if values.size == 0 or not np.all(np.isfinite(values)):
        return math.nan, 0
    floor = max(1e-6 * float(values.max()), 1e-300)
    keep = values > floor
    if np.count_nonzero(keep) < 3:
        return math.nan, int(np.count_nonzero(keep))
    slope = np.polyfit(t[peaks][keep], np.log(values[keep]), 1)[0]
    return float(-slope), int(np.count_nonzero(keep))


def _vibration_decay(run, start_index):
    if run.n_modes < 1 or start_index is None or run.t.size - start_index < 4:
        return None
    t = run.t[start_index:]
    q1 = run.q[start_index:, 0]
    final_value = float(np.mean(q1[_final_slice(q1.size, FINAL_FRACTION)]))
    rate, points = _exp_decay_rate(t, q1 - final_value)
    first = t <= t[0] + VIBRATION_WINDOW_S
    last = t >= t[-1] - VIBRATION_WINDOW_S
    ptp_first = float(np.ptp(q1[first]))
    ptp_last = float(np.ptp(q1[last]))
    ratio = ptp_first / ptp_last if ptp_last > 0 else (math.inf if ptp_first > 0 else math.nan)
    return {'rate_per_s': _finite_or_none(rate), 'points_used': points,
            'final_value': final_value, 'window_s': VIBRATION_WINDOW_S,
            'ptp_first': ptp_first, 'ptp_last': ptp_last,
            'ptp_ratio': ratio if math.isfinite(ratio) else None,
            'windows_overlap': bool(t[-1] - t[0] < 2 * VIBRATION_WINDOW_S)}


def _growth(run, final):
    """Names of signals whose peak-to-peak grows from the 10 % before the end to the end."""
    count = final.stop - final.start
    previous = slice(max(0, final.start - count), final.start)
    if previous.stop - previous.start < 2:
        return []
    if np.all(np.isfinite(run.x_d)):
        candidates = {'x - x_d': run.x - run.x_d}
    else:
        candidates = {'x_dot': run.x_dot}
    if run.n_modes:
        candidates['q_1'] = run.q[:, 0]
    growing = []
    for name, signal in candidates.items():
        before, after = np.ptp(signal[previous]), np.ptp(signal[final])
        scale = max(float(np.max(np.abs(signal))), 1e-300)
        if after > 1.5 * before + 1e-9 * scale:
            growing.append(name)
    return growing


def summarize(run: RunData, final_fraction: float = FINAL_FRACTION,
              settle_tolerance: float = SETTLE_TOLERANCE) -> dict:
    """Reduce a run to the numbers the paper talks about.

    Parameters
    ----------
    run : RunData
    final_fraction : float
        Fraction of the samples, at the end, over which final values are averaged (0, 1].
    settle_tolerance : float
        Peak-to-peak over the final window, relative to the mean, allowed for ``settled``.

    Returns
    -------
    dict
        See ``docs/scenarios.md``; lengths in m, forces in N, times in s, rates in 1/s.
        Quantities that do not apply are None.
    """
    if not isinstance(run, RunData):
        raise TypeError(f'run must be RunData, found {type(run).__name__}')
    if not 0.0 < final_fraction <= 1.0:
        raise ValueError(f'final_fraction must be in (0, 1], found {final_fraction!r}')
    if not settle_tolerance > 0.0:
        raise ValueError(f'settle_tolerance must be > 0, found {settle_tolerance!r}')
    setup = contact_setup(run)
    t = run.t
    n = t.size
    final = _final_slice(n, final_fraction)
    in_contact = run.force > 0.0
    contact_index = int(np.argmax(in_contact)) if np.any(in_contact) else None
    contact_time = float(t[contact_index]) if contact_index is not None else None
    detected_time = _detected_time(run.events)
    separations = 0
    if contact_index is not None:
        after = in_contact[contact_index:]
        separations = int(np.count_nonzero(after[:-1] & ~after[1:]))

    state = np.column_stack([run.theta, run.theta_dot, run.x, run.x_dot, run.force,
                             run.q, run.q_dot])
    finite = bool(np.all(np.isfinite(state)))
    growing = _growth(run, final) if finite else []
    decay = _vibration_decay(run, contact_index) if finite else None
    if decay is not None and decay['rate_per_s'] is not None and decay['points_used'] >= 3 \
            and decay['rate_per_s'] < -GROWTH_RATE_PER_S:
        growing.append(f'q_1 envelope (rate {decay["rate_per_s"]:.3g} 1/s)')
    bounded = finite and float(np.max(np.abs(state))) < 1e3
    stable = finite and bounded and not growing
    if not finite:
        stability_reason = 'non-finite state values'
    elif not bounded:
        stability_reason = 'state exceeds 1e3 in magnitude'
    elif growing:
        stability_reason = 'peak-to-peak grows at the end: ' + ', '.join(growing)
    else:
        stability_reason = 'finite, bounded, no growth in the last 10 %'

    x_wall = setup.wall_position_m
    k_e = setup.wall_stiffness_n_per_m
    stiffness = setup.contact_stiffness_n_per_m
    final_x_d = run.x_d[final]
    desired = (float(np.mean(final_x_d)) if np.all(np.isfinite(final_x_d))
               else setup.desired_position_m)
    depth = desired - x_wall
    penetration = run.x - x_wall
    final_penetration = float(np.mean(penetration[final]))
    final_force = float(np.mean(run.force[final]))
    predicted_penetration = stiffness * depth / (stiffness + k_e)
    predicted_force = stiffness * k_e * depth / (stiffness + k_e)

    def relative(measured, predicted):
        if not math.isfinite(predicted) or predicted == 0.0:
            return None
        return _finite_or_none((measured - predicted) / predicted)

    contact_at_end = bool(np.all(in_contact[final]))

    def steady(signal, level):
        return bool(np.ptp(signal[final]) <= settle_tolerance * max(abs(level), 1e-12))

    if contact_at_end:
        settled = finite and steady(penetration, final_penetration) \
            and steady(run.force, final_force)
    else:
        settled = finite and steady(run.x, float(np.mean(run.x[final])))
    settled = bool(settled)

    free_end = min(v for v in (contact_time, detected_time, math.inf) if v is not None)
    free = (t >= t[0] + TRACKING_SKIP_S) & (t < free_end) & np.isfinite(run.x_d)
    tracking_error = run.x[free] - run.x_d[free]
    tracking_rms = float(np.sqrt(np.mean(tracking_error ** 2))) if tracking_error.size else None
    free_travel = float(np.ptp(run.x_d[free])) if tracking_error.size else None

    command = run.u[np.isfinite(run.u)]
    return {
        'scenario': setup.name,
        'steps': int(n),
        'duration_s': float(t[-1] - t[0]),
        'n_modes': int(run.n_modes),
        'final_window_s': float(t[-1] - t[final.start]),
        'contact_time_s': contact_time,
        'contact_detected_time_s': detected_time,
        'separations': separations,
        'in_contact_at_end': contact_at_end,
        'wall_position_m': _finite_or_none(x_wall),
        'wall_stiffness_n_per_m': _finite_or_none(k_e),
        'contact_impedance_stiffness_n_per_m': _finite_or_none(stiffness),
        'contact_desired_position_m': _finite_or_none(desired),
        'final_penetration_m': _finite_or_none(final_penetration),
        'final_force_n': _finite_or_none(final_force),
        'predicted_penetration_m': _finite_or_none(predicted_penetration),
        'predicted_force_n': _finite_or_none(predicted_force),
        'penetration_relative_error': relative(final_penetration, predicted_penetration),
        'force_relative_error': relative(final_force, predicted_force),
        'settled': settled,
        'tracking_rms_m': _finite_or_none(tracking_rms),
        'tracking_free_travel_m': _finite_or_none(free_travel),
        'vibration_decay': decay,
        'max_abs_command': _finite_or_none(np.max(np.abs(command))) if command.size else None,
        'stable': stable,
        'stability_reason': stability_reason,
        # Time ranges [s] whose plant steps are missing (a damaged or repaired bag): the
        # numbers above are then on incomplete data.
        'data_gaps_s': [list(gap) for gap in run.metadata.get('gaps', [])],
    }


def comparison_numbers(run: RunData, summary: dict) -> dict:
    """The numbers runs are compared by: the tuned design against the paper's rule in a run's
    report (:func:`~.report.tuned_comparison`) and the confirming runs of ``flexlink tune``
    (:func:`~.tune_confirm.confirm_candidate`).

    Parameters
    ----------
    run : RunData
    summary : dict
        Its :func:`summarize` result.

    Returns
    -------
    dict
        ``separations``, ``q1_decay_rate_per_s`` [1/s] (None without contact vibration data),
        ``peak_force_n`` [N], ``max_abs_command`` [rad/s^2], ``final_force_n`` and
        ``predicted_force_n`` [N], ``force_relative_error``, ``settled`` and ``stable``.
        ``peak_force_n`` is None when a force sample is not finite (a run that left the
        finite numbers has no peak force) or there is none.
    """
    decay = summary['vibration_decay'] or {}
    force = np.asarray(run.force, dtype=float)
    peak = float(np.max(force)) if force.size and np.all(np.isfinite(force)) else None
    return {'separations': summary['separations'],
            'q1_decay_rate_per_s': decay.get('rate_per_s'),
            'peak_force_n': peak,
            'max_abs_command': summary['max_abs_command'],
            'final_force_n': summary['final_force_n'],
            'predicted_force_n': summary['predicted_force_n'],
            'force_relative_error': summary['force_relative_error'],
            'settled': summary['settled'], 'stable': summary['stable']}
