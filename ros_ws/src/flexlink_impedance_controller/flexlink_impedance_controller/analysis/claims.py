"""The paper's claims, confronted with the numbers of a run (no rclpy).

Each claim is about a set-up of the paper (MODEL.md section 8: its link, its gains, its walls,
its trajectory), written below as named constants. :func:`claims` compares it with the run's
own effective scenario (:func:`~.data.run_setup`): a claim is judged only on a run of its
set-up, and is "not tested by this run" otherwise, with the values that differ. The verdicts
use the definitions of :mod:`.verdicts` through :func:`~.metrics.summarize`; the claims and
their tests are listed in ``docs/analysis.md`` ("Claims").
"""

from enum import Enum
import math
from typing import Sequence

from flexlink_impedance_controller.control.law_interface import DEFAULT_LAW
from flexlink_impedance_controller.runs.data import run_setup, RunData, RunSetup
from flexlink_impedance_controller.analysis.verdicts import Stability, Trend, UNSTABLE

__all__ = ['claims', 'Verdict', 'VERDICTS', 'STEADY_STATE_TOLERANCE', 'TRACKING_TOLERANCE',
           'PAPER_CONTACT_TIME_S', 'CONTACT_TIME_TOLERANCE_S', 'PAPER_SOFT_WALL',
           'PAPER_STIFF_WALL', 'PAPER_POLE_LIMIT', 'PAPER_CONTACT_IMPEDANCE',
           'PAPER_FREE_IMPEDANCE', 'PAPER_PLANT', 'PAPER_CONTROL', 'PAPER_FREE_GAINS',
           'PAPER_CONTACT_GAINS', 'PAPER_FREE_RAMP', 'PAPER_CONTACT_DEPTH_M', 'PAPER_CASES',
           'setup_differences', 'format_number']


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
#: Real part [rad/s] left of which the paper finds contact unstable for stiff walls.
PAPER_POLE_LIMIT = -20.0
#: The paper's contact and free target impedances (C [N s/m], K [N/m]).
PAPER_CONTACT_IMPEDANCE = (1.8, 12.5)
PAPER_FREE_IMPEDANCE = (2.1, 16.0)
#: The paper's link and plant (MODEL.md section 8): the nominal beam (every ``beam.*`` at its
#: default, the simulated plant the design model's), 4 modes, the wall at 0.16 m without a
#: damper, the tip starting at 0.08 m.
PAPER_PLANT = {'plant.modes': 4, 'wall.position': 0.16, 'wall.damping': 0.0,
               'wall.enabled': True, 'initial.tip_position': 0.08}
#: The paper's controller set-up: 2 design modes, T_c = 1 ms, the command applied at once.
PAPER_CONTROL = {'design.modes': 2, 'control.period': 0.001, 'control.delay_steps': 0}
#: The paper's free-motion gains (vibration poles by the rule -alpha_v zeta_i omega_i +/- j
#: omega_i: no ``vibration.poles``).
PAPER_FREE_GAINS = {'impedance.mass': 0.06, 'impedance.damping': PAPER_FREE_IMPEDANCE[0],
                    'impedance.stiffness': PAPER_FREE_IMPEDANCE[1],
                    'impedance.bandwidth': 15.0, 'vibration.alpha': 50.0, 'reaching.k': 0.2,
                    'reaching.alpha': 1000.0, 'reaching.beta': 500.0}
#: The paper's contact gains of cases (a) and (b) (the reaching gains stay the free ones).
PAPER_CONTACT_GAINS = dict(PAPER_FREE_GAINS, **{
    'impedance.damping': PAPER_CONTACT_IMPEDANCE[0],
    'impedance.stiffness': PAPER_CONTACT_IMPEDANCE[1]})
#: Free-motion x_d = start + rate t [m, m/s] and the contact x_d's depth behind the wall [m].
PAPER_FREE_RAMP = (0.08, 0.05)
PAPER_CONTACT_DEPTH_M = 0.02
#: The paper's cases with a claim of their own: label -> wall stiffness k_e [N/m].
PAPER_CASES = {'a': PAPER_SOFT_WALL, 'b': PAPER_STIFF_WALL}


def format_number(value: float | None, unit: str = '', digits: int = 4) -> str:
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


def _same(value, expected):
    if isinstance(expected, bool) or isinstance(value, bool):
        return value is expected
    if isinstance(expected, (int, float)) and isinstance(value, (int, float)):
        return math.isclose(float(value), float(expected), rel_tol=1e-9, abs_tol=1e-12)
    return value == expected


def setup_differences(setup: RunSetup, phases: Sequence[str] = ('free',),
                      wall_stiffness: float | None = None) -> list[str]:
    """Where the run's set-up differs from the paper's, as ``name = run value (paper:
    value)`` texts; [] when it is the paper's.

    Parameters
    ----------
    setup : RunSetup
        :func:`~.data.run_setup` of the run.
    phases : tuple of str
        The gain sets compared: ``'free'`` (:data:`PAPER_FREE_GAINS` and x_d ramp) and/or
        ``'contact'`` (:data:`PAPER_CONTACT_GAINS`, x_d :data:`PAPER_CONTACT_DEPTH_M` behind
        the wall).
    wall_stiffness : float, optional
        k_e [N/m] of the case (not compared when None).
    """
    from flexlink_plant.params import BEAM_SPECS

    different = []

    def compare(label, value, expected):
        if not _same(value, expected):
            different.append(f'{label} = {value!r} (paper: {expected!r})')

    for name, expected in PAPER_PLANT.items():
        compare(name, setup.plant.get(name), expected)
    for spec in BEAM_SPECS:
        compare(spec.name, setup.free.get(spec.name), spec.default)
    if setup.simulated_plant:
        different.append('simulated plant: ' + ', '.join(
            f'{name} = {value!r}' for name, value in setup.simulated_plant.items())
            + ' (paper: the design model)')
    for name, expected in PAPER_CONTROL.items():
        compare(name, setup.free.get(name), expected)
    # The claims are the paper's law's: another law's run is not their set-up.
    compare('controller.law', setup.free.get('controller.law', DEFAULT_LAW), DEFAULT_LAW)
    if wall_stiffness is not None:
        compare('wall.stiffness', setup.plant.get('wall.stiffness'), wall_stiffness)
    for phase in phases:
        values = setup.free if phase == 'free' else setup.contact
        if values is None:
            different.append(f'no {phase} phase (paper: one)')
            continue
        gains = PAPER_FREE_GAINS if phase == 'free' else PAPER_CONTACT_GAINS
        for name, expected in gains.items():
            compare(f'{phase} {name}', values.get(name), expected)
        if setup.explicit_poles(phase):
            different.append(f'{phase} vibration.poles = {list(values["vibration.poles"])!r} '
                             '(paper: the rule -alpha_v zeta_i omega_i +/- j omega_i)')
    if 'free' in phases:
        expected_text = (f'ramp x_d = {PAPER_FREE_RAMP[0]:g} + {PAPER_FREE_RAMP[1]:g} t [m]')
        if setup.free_desired != expected_text:
            different.append(f'free x_d: {setup.free_desired} (paper: {expected_text})')
    if 'contact' in phases and setup.contact is not None:
        wall = setup.plant.get('wall.position')
        expected_text = (f'constant x_d = {wall + PAPER_CONTACT_DEPTH_M:g} m'
                         if isinstance(wall, (int, float)) else '')
        if not setup.contact_desired.startswith(expected_text):
            different.append(f'contact x_d: {setup.contact_desired} (paper: wall + '
                             f'{PAPER_CONTACT_DEPTH_M:g} m)')
    return different


def _not_this_setup(label, differences):
    return f'not {label} set-up: ' + '; '.join(differences)


def _phase_text(summary, phase):
    judged = (summary.get('phases') or {}).get(phase)
    if judged is None:
        return f'no {phase} phase'
    start, end = judged['span_s']
    return f'{phase} phase {start:.3f} to {end:.3f} s: {judged["verdict"]} ({judged["reason"]})'


def _gains_text(values, poles, explicit):
    mass, damping, stiffness = (values['impedance.mass'], values['impedance.damping'],
                                values['impedance.stiffness'])
    vibration = ', '.join(f'{p.real:.4g} +/- {abs(p.imag):.4g}j' for p in poles[2::2])
    rule = 'vibration.poles' if explicit else f'alpha_v = {values["vibration.alpha"]:g} rule'
    return (f'M = {mass:g} kg, C = {damping:g} N s/m, K = {stiffness:g} N/m, vibration poles '
            f'{vibration or "none"} ({rule})')


def claims(run: RunData, summary: dict, compare_to: dict | None = None) -> list:
    """Confront a run with the paper's claims (``docs/analysis.md``, "Claims").

    Parameters
    ----------
    run : RunData
    summary : dict
        From :func:`~.metrics.summarize`.
    compare_to : dict, optional
        label -> summary of other runs; a case (a) summary (k_e 100 N/m, contact K 12.5 N/m)
        here lets the stiff-wall comparison claim be judged.

    Returns
    -------
    list of dict
        Each with ``id``, ``claim``, ``measured`` (the run's set-up and phase judged, with
        numbers) and ``verdict`` (one of :data:`VERDICTS`).
    """
    number = format_number
    setup = run_setup(run)
    result = []
    contact_time = summary['contact_time_s']
    k_e = summary['wall_stiffness_n_per_m']
    phases = summary.get('phases') or {}
    free_phase, contact_phase = phases.get('free'), phases.get('contact')
    unknown = 'set-up unknown: the run holds no scenario that resolves'

    def differences(*phases_compared, wall=None):
        return None if setup is None else setup_differences(setup, phases_compared, wall)

    # 1. free motion
    text = "Stable free motion tracking x_d with the paper's free gains (before contact)"
    rms, travel = summary['tracking_rms_m'], summary['tracking_free_travel_m']
    different = differences('free')
    if different is None or different:
        result.append(_claim('free_tracking', text,
                             unknown if different is None
                             else _not_this_setup("the paper's free-motion", different),
                             Verdict.NOT_TESTED))
    elif rms is None or not travel or free_phase is None:
        result.append(_claim('free_tracking', text, 'no free-phase samples with x_d after '
                             '0.2 s', Verdict.NOT_TESTED))
    else:
        first, last = summary['tracking_span_s']
        verdict = Stability(free_phase['verdict'])
        if verdict in UNSTABLE or rms > TRACKING_TOLERANCE * travel:
            outcome = Verdict.DOES_NOT_HOLD
        elif verdict is Stability.NOT_RESOLVED:
            outcome = Verdict.NOT_REPRODUCED  # tracks, but too short to judge stable
        else:
            outcome = Verdict.HOLDS
        result.append(_claim(
            'free_tracking', text,
            f'{_gains_text(setup.free, setup.free_poles, False)}; '  # type: ignore[union-attr]
            'RMS(x - x_d) = '
            f'{number(rms * 1e3, "mm")} from {first:.3f} to {last:.3f} s, x_d travel '
            f'{number(travel * 1e3, "mm")} (tolerance {TRACKING_TOLERANCE:.0%} of travel); '
            f'{_phase_text(summary, "free")}', outcome))

    # 2. contact time
    text = (f'Contact is reached at about t = {PAPER_CONTACT_TIME_S:g} s (detected from the '
            "force) on the paper's free motion and wall position")
    different = differences('free')
    if different is None or different:
        result.append(_claim('contact_time', text,
                             unknown if different is None
                             else _not_this_setup("the paper's free-motion", different),
                             Verdict.NOT_TESTED))
    elif contact_time is None:
        result.append(_claim('contact_time', text, 'no contact in this run',
                             Verdict.NOT_REPRODUCED))
    else:
        ok = abs(contact_time - PAPER_CONTACT_TIME_S) <= CONTACT_TIME_TOLERANCE_S
        result.append(_claim(
            'contact_time', text,
            f'first f > 0 at {number(contact_time, "s")}, switch event at '
            f'{number(summary["contact_detected_time_s"], "s")} (tolerance '
            f'{CONTACT_TIME_TOLERANCE_S:g} s), wall at {number(summary["wall_position_m"], "m")}',
            _held(ok)))

    def contact_measured():
        gains = _gains_text(setup.contact, setup.contact_poles, setup.explicit_poles('contact'))
        return (f'k_e = {number(k_e, "N/m")}, contact {gains}; '
                f'{_phase_text(summary, "contact")}; separations after first contact: '
                f'{summary["separations"]}; in contact at end: {summary["in_contact_at_end"]}; '
                f'q_1 {_envelope_text(contact_phase, "q_1")}')

    # 3. case (a)
    text = (f'Soft wall, case (a) (k_e = {PAPER_SOFT_WALL:g} N/m, contact K = '
            f'{PAPER_CONTACT_IMPEDANCE[1]:g} N/m): stable contact, link vibration dies out')
    different = differences('free', 'contact', wall=PAPER_SOFT_WALL)
    if different is None or different:
        result.append(_claim('soft_wall_contact', text,
                             unknown if different is None
                             else _not_this_setup("case (a)'s", different), Verdict.NOT_TESTED))
    elif contact_phase is None or contact_time is None:
        result.append(_claim('soft_wall_contact', text, 'no contact in this run',
                             Verdict.NOT_REPRODUCED))
    else:
        q1 = contact_phase['envelopes'].get('q_1', {})
        dies = q1.get('trend') in (Trend.DECAYING.value, Trend.AT_REST.value)
        verdict = Stability(contact_phase['verdict'])
        bounced = summary['separations'] > 0 or not summary['in_contact_at_end']
        if verdict in UNSTABLE or bounced:
            outcome = Verdict.DOES_NOT_HOLD
        elif verdict is Stability.NOT_RESOLVED or q1.get('trend') == Trend.NOT_RESOLVED.value:
            outcome = Verdict.NOT_REPRODUCED  # too short to see the vibration die out
        else:
            outcome = _held(dies)
        result.append(_claim('soft_wall_contact', text, contact_measured(), outcome))

    # 4. case (b)
    text = (f'Stiff wall, case (b) (k_e = {PAPER_STIFF_WALL:g} N/m, contact K = '
            f'{PAPER_CONTACT_IMPEDANCE[1]:g} N/m): contact stays stable')
    stiff = differences('free', 'contact', wall=PAPER_STIFF_WALL)
    if stiff is None or stiff:
        result.append(_claim('stiff_wall_contact', text,
                             unknown if stiff is None
                             else _not_this_setup("case (b)'s", stiff), Verdict.NOT_TESTED))
    elif contact_phase is None or contact_time is None:
        result.append(_claim('stiff_wall_contact', text, 'no contact in this run',
                             Verdict.NOT_REPRODUCED))
    else:
        verdict = Stability(contact_phase['verdict'])
        tip = contact_phase['envelopes'].get('tip', {})
        if verdict is Stability.STABLE and summary['in_contact_at_end']:
            outcome = Verdict.HOLDS
        elif verdict is Stability.NOT_RESOLVED or (
                verdict is Stability.LIMIT_CYCLE and tip.get('trend') == Trend.DECAYING.value):
            outcome = Verdict.NOT_REPRODUCED  # too short, or still bouncing with a decay
        else:
            outcome = Verdict.DOES_NOT_HOLD
        result.append(_claim('stiff_wall_contact', text, contact_measured(), outcome))

    text = ('Stiff wall, case (b): larger vibration and larger steady-state errors than the '
            'soft wall of case (a)')
    references = {label: other for label, other in (compare_to or {}).items()
                  if _is_case_a(other)}
    if stiff is None or stiff or contact_time is None:
        result.append(_claim('stiff_wall_larger_errors', text,
                             unknown if stiff is None else
                             _not_this_setup("case (b)'s", stiff) if stiff else 'no contact',
                             Verdict.NOT_TESTED))
    elif not references:
        result.append(_claim('stiff_wall_larger_errors', text,
                             'needs a case (a) run for comparison (pass compare_to); this run: '
                             f'q_1 peak-to-peak in the first contact window '
                             f'{number(_contact_vibration(summary))}; steady position error '
                             f'x - x_d = {number(_position_error(summary), "m")}',
                             Verdict.NOT_TESTED))
    else:
        label, other = next(iter(references.items()))
        vib_b, vib_a = _contact_vibration(summary), _contact_vibration(other)
        err_b, err_a = _position_error(summary), _position_error(other)
        comparable = None not in (vib_a, vib_b, err_a, err_b)
        ok = comparable and vib_b > vib_a and abs(err_b) > abs(err_a)
        window = (summary.get('contact_vibration') or {}).get('window_s', 0.5)
        result.append(_claim(
            'stiff_wall_larger_errors', text,
            f'q_1 peak-to-peak, first {window:g} s of contact: {number(vib_b)} here vs '
            f'{number(vib_a)} in {label}; steady |x - x_d|: {number(err_b and abs(err_b), "m")}'
            f' here vs {number(err_a and abs(err_a), "m")} in {label}',
            _held(ok) if comparable else Verdict.NOT_REPRODUCED))

    # 5. steady state: the theory of eqs. 69-71, for any contact set-up
    stiffness = summary['contact_impedance_stiffness_n_per_m']
    desired, wall = summary['contact_desired_position_m'], summary['wall_position_m']
    depth = None if None in (desired, wall) else desired - wall
    text = (f'Steady state of eqs. 69-71 (this run: K = {number(stiffness, "N/m")}, k_e = '
            f'{number(k_e, "N/m")}, d = {number(depth and depth * 1e3, "mm")}): penetration '
            f'K d/(K + k_e) = {number(summary["predicted_penetration_m"], "m")}, force '
            f'K k_e d/(K + k_e) = {number(summary["predicted_force_n"], "N")}, within '
            f'{STEADY_STATE_TOLERANCE:.0%}')
    pen_err, force_err = summary['penetration_relative_error'], summary['force_relative_error']
    settle = summary['settle']
    measured = (f'final means over {_window_text(summary)}: penetration '
                f'{number(summary["final_penetration_m"], "m")} (rel. error {number(pen_err)}), '
                f'force {number(summary["final_force_n"], "N")} (rel. error '
                f'{number(force_err)}); settled: {summary["settled"]} ({settle["reason"]})')
    steady = settle['steady']
    if contact_phase is None or contact_time is None or pen_err is None or force_err is None:
        result.append(_claim('steady_state', text, measured + '; no contact or no prediction',
                             Verdict.NOT_TESTED))
    elif not steady:
        result.append(_claim('steady_state', text, measured + '; the run is not at a steady '
                             'state', Verdict.NOT_REPRODUCED))
    else:
        ok = abs(pen_err) <= STEADY_STATE_TOLERANCE and abs(force_err) <= STEADY_STATE_TOLERANCE
        result.append(_claim('steady_state', text, measured, _held(ok)))

    # 6. pole sweep
    poles = setup.contact_poles[:2] if setup is not None and setup.contact_poles else None
    pole_text = ('contact impedance poles of this run: '
                 + ', '.join(f'{p.real:.4g}{p.imag:+.4g}j' for p in poles)
                 if poles else 'contact impedance poles unknown')
    result.append(_claim(
        'pole_limit', f'Moving the target impedance poles left of about {PAPER_POLE_LIMIT:g} '
        'makes contact unstable for stiff walls',
        pole_text + '; needs a sweep over pole locations', Verdict.NOT_TESTED))
    return result


def _envelope_text(phase, name):
    if phase is None or name not in phase['envelopes']:
        return 'not judged'
    envelope = phase['envelopes'][name]
    rate, ci = envelope['decay_rate_per_s'], envelope['decay_rate_ci_per_s']
    if rate is None:
        return envelope['trend']
    return (f'{envelope["trend"]}, decay rate {rate:.3g} 1/s (95 % CI {ci[0]:.3g} to '
            f'{ci[1]:.3g})')


def _window_text(summary):
    span = summary.get('final_window_data_s')
    if not span:
        return 'no final window'
    return f'{span[0]:.3f} to {span[1]:.3f} s'


def _is_case_a(summary):
    return (_same(summary.get('wall_stiffness_n_per_m'), PAPER_SOFT_WALL)
            and _same(summary.get('contact_impedance_stiffness_n_per_m'),
                      PAPER_CONTACT_IMPEDANCE[1]))


def _contact_vibration(summary):
    vibration = summary.get('contact_vibration')
    return None if vibration is None else vibration['q1_ptp_first']


def _position_error(summary):
    pen, desired, wall = (summary.get('final_penetration_m'),
                          summary.get('contact_desired_position_m'),
                          summary.get('wall_position_m'))
    if None in (pen, desired, wall):
        return None
    return pen + wall - desired
