"""The paper's claims, confronted with the numbers of a run (no rclpy).

The paper's numbers the verdicts use are the named constants below; :func:`claims` gives one
verdict per claim from a run's :func:`~.metrics.summarize` result. The claims and their tests
are listed in ``docs/scenarios.md`` ("Analysis"), the paper's cases in "The four cases".
"""

from enum import Enum
import math

import numpy as np

from .metrics import TRACKING_SKIP_S, VIBRATION_WINDOW_S
from .rundata import contact_setup, RunData
from .surface import impedance_roots

__all__ = ['claims', 'Verdict', 'VERDICTS', 'STEADY_STATE_TOLERANCE', 'TRACKING_TOLERANCE',
           'PAPER_CONTACT_TIME_S', 'CONTACT_TIME_TOLERANCE_S', 'PAPER_SOFT_WALL',
           'PAPER_STIFF_WALL', 'STIFF_WALL_BOUNDARY', 'PAPER_POLE_LIMIT',
           'PAPER_CONTACT_IMPEDANCE', 'PAPER_FREE_IMPEDANCE', 'format_number', 'vibration_text']


class Verdict(str, Enum):
    """What a run says about a claim (the value is the text of the report)."""

    HOLDS = 'holds'
    DOES_NOT_HOLD = 'does not hold'
    NOT_REPRODUCED = 'not reproduced'
    NOT_TESTED = 'not tested by this run'


#: Verdicts a claim can get.
VERDICTS = tuple(v.value for v in Verdict)
#: Relative tolerance of the eqs. 69-71 steady-state claim.
STEADY_STATE_TOLERANCE = 0.05
#: Free-phase tracking RMS, relative to the travel of x_d over the free phase, that counts
#: as tracking.
TRACKING_TOLERANCE = 0.05
#: The paper's time of first contact [s] and the tolerance it is checked with [s].
PAPER_CONTACT_TIME_S = 1.6
CONTACT_TIME_TOLERANCE_S = 0.1
#: Wall stiffnesses of the paper's soft case (a) and stiff case (b) [N/m].
PAPER_SOFT_WALL = 100.0
PAPER_STIFF_WALL = 1000.0
#: Wall stiffness [N/m] separating the soft case from the stiff one: their geometric mean.
STIFF_WALL_BOUNDARY = math.sqrt(PAPER_SOFT_WALL * PAPER_STIFF_WALL)
#: Real part [rad/s] left of which the paper finds contact unstable for stiff walls.
PAPER_POLE_LIMIT = -20.0
#: The paper's contact and free target impedances (C [N s/m], K [N/m]).
PAPER_CONTACT_IMPEDANCE = (1.8, 12.5)
PAPER_FREE_IMPEDANCE = (2.1, 16.0)


def format_number(value, unit: str = '', digits: int = 4) -> str:
    """``value`` with ``digits`` significant digits and its unit; 'n/a' when unknown."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return 'n/a'
    return f'{value:.{digits}g}{" " + unit if unit else ""}'


def _claim(identifier, text, measured, verdict):
    """One claim as written to ``summary.json`` and the report: the verdict as its text."""
    if not isinstance(verdict, Verdict):
        raise TypeError(f'verdict must be a Verdict, found {type(verdict).__name__} '
                        f'{verdict!r}')
    return {'id': identifier, 'claim': text, 'measured': measured, 'verdict': verdict.value}


def _held(ok) -> Verdict:
    """:attr:`Verdict.HOLDS` when ``ok``, else :attr:`Verdict.DOES_NOT_HOLD`."""
    return Verdict.HOLDS if ok else Verdict.DOES_NOT_HOLD


def _impedance_poles(setup):
    mass, damping, stiffness = (setup.contact_mass_kg, setup.contact_damping_n_s_per_m,
                                setup.contact_stiffness_n_per_m)
    if not all(math.isfinite(v) for v in (mass, damping, stiffness)) or mass <= 0:
        return None
    return [complex(p) for p in impedance_roots(mass, damping, stiffness)]


def vibration_text(decay) -> str:
    """The contact vibration decay of :func:`~.metrics.summarize` in words."""
    if decay is None:
        return 'no contact vibration data'
    number = format_number
    return (f'q_1 decay rate {number(decay["rate_per_s"], "1/s")}, peak-to-peak first/last '
            f'{VIBRATION_WINDOW_S:g} s of contact {number(decay["ptp_first"])} / '
            f'{number(decay["ptp_last"])} (ratio {number(decay["ptp_ratio"])})')


def claims(run: RunData, summary: dict, compare_to: dict = None) -> list:
    """Confront a run with the paper's claims (``docs/scenarios.md``, "Analysis").

    Parameters
    ----------
    run : RunData
    summary : dict
        From :func:`summarize`.
    compare_to : dict, optional
        label -> summary of other runs; a soft-wall (k_e < ``STIFF_WALL_BOUNDARY``, 316 N/m)
        summary here lets the stiff-wall comparison claim be judged.

    Returns
    -------
    list of dict
        Each with ``id``, ``claim``, ``measured`` (text with numbers) and ``verdict`` (one of
        :data:`VERDICTS`).
    """
    number = format_number
    result = []
    stable = summary['stable']
    contact_time = summary['contact_time_s']
    k_e = summary['wall_stiffness_n_per_m']

    # 1. free motion
    rms, travel = summary['tracking_rms_m'], summary['tracking_free_travel_m']
    text = 'Stable free motion tracking x_d (before contact)'
    if rms is None or not travel:
        result.append(_claim('free_tracking', text, 'no free-phase samples with x_d after '
                             f'{TRACKING_SKIP_S:g} s', Verdict.NOT_TESTED))
    else:
        free = run.t < (contact_time if contact_time is not None else math.inf)
        free_finite = bool(np.all(np.isfinite(run.x[free])))
        ok = free_finite and rms <= TRACKING_TOLERANCE * travel
        result.append(_claim(
            'free_tracking', text,
            f'RMS(x - x_d) = {number(rms * 1e3, "mm")} from {TRACKING_SKIP_S:g} s to contact, '
            f'x_d travel {number(travel * 1e3, "mm")} (tolerance '
            f'{TRACKING_TOLERANCE:.0%} of travel); state finite: {free_finite}',
            _held(ok)))

    # 2. contact time
    text = (f'Contact is reached at about t = {PAPER_CONTACT_TIME_S:g} s (detected from the '
            f'force)')
    if contact_time is None:
        result.append(_claim('contact_time', text, 'no contact in this run',
                             Verdict.NOT_REPRODUCED))
    else:
        ok = abs(contact_time - PAPER_CONTACT_TIME_S) <= CONTACT_TIME_TOLERANCE_S
        result.append(_claim(
            'contact_time', text,
            f'first f > 0 at {number(contact_time, "s")}, switch event at '
            f'{number(summary["contact_detected_time_s"], "s")} (tolerance '
            f'{CONTACT_TIME_TOLERANCE_S:g} s)',
            _held(ok)))

    decay = summary['vibration_decay']
    contact_text = (f'stable: {stable} ({summary["stability_reason"]}); separations after '
                    f'first contact: {summary["separations"]}; in contact at end: '
                    f'{summary["in_contact_at_end"]}; {vibration_text(decay)}')
    soft = k_e is not None and k_e < STIFF_WALL_BOUNDARY

    # 3. case (a)
    text = (f'Soft wall (case a, k_e = {PAPER_SOFT_WALL:g} N/m): stable contact, link '
            f'vibration dies out')
    if k_e is None or not soft:
        result.append(_claim('soft_wall_contact', text,
                             f'this run has k_e = {number(k_e, "N/m")}', Verdict.NOT_TESTED))
    elif contact_time is None:
        result.append(_claim('soft_wall_contact', text, 'no contact in this run',
                             Verdict.NOT_REPRODUCED))
    else:
        dies = (decay is not None and decay['rate_per_s'] is not None
                and decay['rate_per_s'] > 0 and (decay['ptp_ratio'] is None
                                                 or decay['ptp_ratio'] > 1.0))
        ok = stable and summary['in_contact_at_end'] and summary['separations'] == 0 and dies
        result.append(_claim('soft_wall_contact', text, contact_text,
                             _held(ok)))

    # 4. case (b)
    text = f'Stiff wall (case b, k_e = {PAPER_STIFF_WALL:g} N/m): contact stays stable'
    stiff = k_e is not None and not soft
    if not stiff:
        result.append(_claim('stiff_wall_contact', text,
                             f'this run has k_e = {number(k_e, "N/m")}', Verdict.NOT_TESTED))
    elif contact_time is None:
        result.append(_claim('stiff_wall_contact', text, 'no contact in this run',
                             Verdict.NOT_REPRODUCED))
    else:
        ok = stable and summary['in_contact_at_end']
        result.append(_claim('stiff_wall_contact', text, contact_text,
                             _held(ok)))
    text = ('Stiff wall (case b): larger vibration and larger steady-state errors than the '
            'soft wall (case a)')
    references = {label: other for label, other in (compare_to or {}).items()
                  if other.get('wall_stiffness_n_per_m') is not None
                  and other['wall_stiffness_n_per_m'] < STIFF_WALL_BOUNDARY}
    if not stiff or contact_time is None:
        result.append(_claim('stiff_wall_larger_errors', text,
                             f'this run has k_e = {number(k_e, "N/m")}'
                             + ('' if contact_time is not None else ', no contact'),
                             Verdict.NOT_TESTED))
    elif not references:
        result.append(_claim('stiff_wall_larger_errors', text,
                             'needs a case (a) run for comparison (pass compare_to); this run: '
                             f'{vibration_text(decay)}; steady position error x - x_d = '
                             f'{number(_position_error(summary), "m")}', Verdict.NOT_TESTED))
    else:
        label, other = next(iter(references.items()))
        vib_b, vib_a = _contact_vibration(summary), _contact_vibration(other)
        err_b, err_a = _position_error(summary), _position_error(other)
        comparable = None not in (vib_a, vib_b, err_a, err_b)
        ok = comparable and vib_b > vib_a and abs(err_b) > abs(err_a)
        result.append(_claim(
            'stiff_wall_larger_errors', text,
            f'q_1 peak-to-peak, first {VIBRATION_WINDOW_S:g} s of contact: {number(vib_b)} here '
            f'vs {number(vib_a)} in {label}; steady |x - x_d|: {number(err_b and abs(err_b), "m")}'
            f' here vs {number(err_a and abs(err_a), "m")} in {label}',
            _held(ok) if comparable else Verdict.NOT_REPRODUCED))

    # 5. steady state
    text = ('Steady state of eqs. 69-71: penetration K d/(K + k_e), force K k_e d/(K + k_e), '
            f'within {STEADY_STATE_TOLERANCE:.0%}')
    pen_err, force_err = summary['penetration_relative_error'], summary['force_relative_error']
    measured = (f'penetration {number(summary["final_penetration_m"], "m")} vs predicted '
                f'{number(summary["predicted_penetration_m"], "m")} (rel. error '
                f'{number(pen_err)}); force {number(summary["final_force_n"], "N")} vs predicted '
                f'{number(summary["predicted_force_n"], "N")} (rel. error {number(force_err)}); '
                f'K = {number(summary["contact_impedance_stiffness_n_per_m"], "N/m")}, '
                f'k_e = {number(k_e, "N/m")}, settled: {summary["settled"]}')
    if contact_time is None or pen_err is None or force_err is None:
        result.append(_claim('steady_state', text, measured + '; no contact or no prediction',
                             Verdict.NOT_TESTED if contact_time is None
                             else Verdict.NOT_REPRODUCED))
    elif not (summary['settled'] and summary['in_contact_at_end'] and stable):
        result.append(_claim('steady_state', text, measured + '; run not at a steady state',
                             Verdict.NOT_REPRODUCED))
    else:
        ok = abs(pen_err) <= STEADY_STATE_TOLERANCE and abs(force_err) <= STEADY_STATE_TOLERANCE
        result.append(_claim('steady_state', text, measured,
                             _held(ok)))

    # 6. pole sweep
    poles = _impedance_poles(contact_setup(run))
    pole_text = ('contact impedance poles of this run: '
                 + ', '.join(f'{p.real:.4g}{p.imag:+.4g}j' for p in poles)
                 if poles is not None else 'contact impedance poles unknown')
    result.append(_claim(
        'pole_limit', f'Moving the target impedance poles left of about {PAPER_POLE_LIMIT:g} '
        'makes contact unstable for stiff walls',
        pole_text + '; needs a sweep over pole locations', Verdict.NOT_TESTED))
    return result


def _contact_vibration(summary):
    decay = summary.get('vibration_decay')
    return None if decay is None else decay['ptp_first']


def _position_error(summary):
    pen, desired, wall = (summary.get('final_penetration_m'),
                          summary.get('contact_desired_position_m'),
                          summary.get('wall_position_m'))
    if None in (pen, desired, wall):
        return None
    return pen + wall - desired
