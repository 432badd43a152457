"""The numbers the paper talks about, measured on one run (no rclpy).

:func:`summarize` reduces a :class:`~.data.RunData` to contact time, separations,
steady-state penetration and force against the prediction of eqs. 69-71, tracking error,
the envelope of each mode and the verdicts of :mod:`.verdicts` (diverged, growing, limit
cycle, stable, settled; the decay rate of each mode); the keys are documented in
``docs/analysis.md``. :func:`comparison_numbers` picks the few of them that runs are compared
by, side by side.
"""

import math

import numpy as np

from flexlink_impedance_controller.runs.data import contact_setup, RunData
from flexlink_impedance_controller.analysis.verdicts import (
    assess_phase, final_window, FINAL_FRACTION, phase_bounds, plant_stop, predicted_equilibrium,
    run_extent, run_stability, settle_check, SETTLE_TOLERANCE, Stability)

__all__ = ['summarize', 'comparison_numbers', 'FINAL_FRACTION', 'SETTLE_TOLERANCE',
           'TRACKING_SKIP_S', 'VIBRATION_WINDOW_S']

#: Start-up time excluded from the free-phase tracking RMS [s].
TRACKING_SKIP_S = 0.2
#: Window at the start and end of contact for the q_1 peak-to-peak [s] (the stiff-wall
#: comparison of larger vibration).
VIBRATION_WINDOW_S = 0.5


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


def _contact_ptp(run, start):
    """q_1 peak to peak over the first and last :data:`VIBRATION_WINDOW_S` of contact."""
    if run.n_modes < 1 or start >= run.t.size - 1:
        return None
    t, q1 = run.t[start:], run.q[start:, 0]
    if not np.all(np.isfinite(q1)):
        return None
    first = t <= t[0] + VIBRATION_WINDOW_S
    last = t >= t[-1] - VIBRATION_WINDOW_S
    return {'window_s': VIBRATION_WINDOW_S, 'q1_ptp_first': float(np.ptp(q1[first])),
            'q1_ptp_last': float(np.ptp(q1[last])),
            'windows_overlap': bool(t[-1] - t[0] < 2 * VIBRATION_WINDOW_S)}


def summarize(run: RunData, final_fraction: float = FINAL_FRACTION,
              settle_tolerance: float = SETTLE_TOLERANCE) -> dict:
    """Reduce a run to the numbers the paper talks about and the verdicts of
    :mod:`.verdicts`.

    Parameters
    ----------
    run : RunData
    final_fraction : float
        Fraction of the run's duration, at its end, that makes the final window (0, 1].
    settle_tolerance : float
        Largest deviation from the eqs. 69-71 equilibrium, relative, for ``settled``.

    Returns
    -------
    dict
        See ``docs/analysis.md``; lengths in m, forces in N, times in s, rates in 1/s.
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
    start_s, end_s = run_extent(run)
    final = final_window(run, final_fraction)
    window = final.indices
    in_contact = run.force > 0.0
    contact_index = int(np.argmax(in_contact)) if np.any(in_contact) else None
    contact_time = float(t[contact_index]) if contact_index is not None else None
    detected_time = _detected_time(run.events)
    separations = 0
    if contact_index is not None:
        after = in_contact[contact_index:]
        separations = int(np.count_nonzero(after[:-1] & ~after[1:]))

    # The verdicts, phase by phase (docs/analysis.md).
    x_wall = setup.wall_position_m
    stopped = plant_stop(run)
    boundary = phase_bounds(run)
    phases = {}
    if boundary >= 2:
        phases['free'] = assess_phase(run, 'free', 0, boundary, final, stopped, x_wall)
    if n - boundary >= 2:
        phases['contact'] = assess_phase(run, 'contact', boundary, n, final, stopped, x_wall)
    elif 'free' not in phases:  # fewer than 2 samples on either side: judge the whole run
        phases['free'] = assess_phase(run, 'free', 0, n, final, stopped, x_wall)
    stability = run_stability(p.verdict for p in phases.values())
    judged = next(p for p in reversed(list(phases.values())) if p.verdict is stability)
    last = list(phases.values())[-1]
    q1 = last.fits.get('q_1')

    k_e = setup.wall_stiffness_n_per_m
    stiffness = setup.contact_stiffness_n_per_m
    final_x_d = run.x_d[window]
    desired = (float(np.mean(final_x_d)) if final_x_d.size and np.all(np.isfinite(final_x_d))
               else setup.desired_position_m)
    depth = desired - x_wall
    penetration = run.x - x_wall
    final_penetration = float(np.mean(penetration[window]))
    final_force = float(np.mean(run.force[window]))
    predicted_penetration, predicted_force = predicted_equilibrium(stiffness, k_e, depth)

    def relative(measured, predicted):
        if not math.isfinite(predicted) or predicted == 0.0:
            return None
        return _finite_or_none((measured - predicted) / predicted)

    contact_at_end = bool(np.all(in_contact[window]))
    contact_phase = phases.get('contact')
    decay, no_decay = contact_phase.tip_decay() if contact_phase else (None, '')
    settle = settle_check(run, final, predicted_penetration, predicted_force, x_wall, decay,
                          no_decay, settle_tolerance)
    if contact_phase is None:
        settle['reason'] = 'no contact phase: ' + settle['reason'] if settle['reason'] \
            else 'no contact phase'

    free_end = min(v for v in (contact_time, detected_time, math.inf) if v is not None)
    free = (t >= start_s + TRACKING_SKIP_S) & (t < free_end) & np.isfinite(run.x_d)
    tracking_error = run.x[free] - run.x_d[free]
    tracking_rms = float(np.sqrt(np.mean(tracking_error ** 2))) if tracking_error.size else None
    free_travel = float(np.ptp(run.x_d[free])) if tracking_error.size else None
    tracking_span = [float(t[free][0]), float(t[free][-1])] if tracking_error.size else None

    command = run.u[np.isfinite(run.u)]
    return {
        'scenario': setup.name,
        'steps': int(n),
        # The run's duration: a bag that lost its first or last steps still started at its
        # first missing step and ended at its last (data_span_s is what was recorded).
        'duration_s': float(end_s - start_s),
        'data_span_s': [float(t[0]), float(t[-1])],
        'n_modes': int(run.n_modes),
        'final_window_s': float(final.end_s - final.start_s),
        'final_window_data_s': final.span(t),
        'final_window_complete': final.complete,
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
        'settled': settle['settled'],
        'settle': settle,
        'tracking_rms_m': _finite_or_none(tracking_rms),
        'tracking_free_travel_m': _finite_or_none(free_travel),
        'tracking_span_s': tracking_span,
        'q1_decay_rate_per_s': None if q1 is None else _finite_or_none(q1.decay_rate_per_s),
        'q1_decay_rate_ci_per_s': None if q1 is None or q1.decay_rate_ci_per_s is None
        else [float(v) for v in q1.decay_rate_ci_per_s],
        'q1_decay_phase': last.phase if q1 is not None else None,
        'contact_vibration': _contact_ptp(run, boundary) if contact_phase else None,
        'max_abs_command': _finite_or_none(np.max(np.abs(command))) if command.size else None,
        'stability': stability.value,
        # True, False, or None when not resolved (too short to judge).
        'stable': None if stability is Stability.NOT_RESOLVED else stability is Stability.STABLE,
        'stability_phase': judged.phase,
        'stability_reason': f'{judged.phase} phase: {judged.reason}',
        'phases': {name: phase.as_dict() for name, phase in phases.items()},
        # Time ranges [s] whose plant steps are missing (a damaged or repaired bag): the
        # numbers above are then on incomplete data.
        'data_gaps_s': [list(gap) for gap in run.metadata.get('gaps', [])],
    }


def comparison_numbers(run: RunData, summary: dict) -> dict:
    """The numbers runs are compared by: the tuned design against the paper's rule in a run's
    report (:func:`~.report.tuned_comparison`) and the confirming runs of ``flexlink tune``
    (:func:`~.tuner_confirm.confirm_candidate`).

    Parameters
    ----------
    run : RunData
    summary : dict
        Its :func:`summarize` result.

    Returns
    -------
    dict
        ``separations``, ``q1_decay_rate_per_s`` [1/s] (positive = decaying; None when not
        resolved),
        ``peak_force_n`` [N], ``max_abs_command`` [rad/s^2], ``final_force_n`` and
        ``predicted_force_n`` [N], ``force_relative_error``, ``settled``, ``stable`` and
        ``stability`` (:mod:`.verdicts`).
        ``peak_force_n`` is None when a force sample is not finite (a run that left the
        finite numbers has no peak force) or there is none.
    """
    force = np.asarray(run.force, dtype=float)
    peak = float(np.max(force)) if force.size and np.all(np.isfinite(force)) else None
    return {'separations': summary['separations'],
            'q1_decay_rate_per_s': summary['q1_decay_rate_per_s'],
            'peak_force_n': peak,
            'max_abs_command': summary['max_abs_command'],
            'final_force_n': summary['final_force_n'],
            'predicted_force_n': summary['predicted_force_n'],
            'force_relative_error': summary['force_relative_error'],
            'settled': summary['settled'], 'stable': summary['stable'],
            'stability': summary['stability']}
