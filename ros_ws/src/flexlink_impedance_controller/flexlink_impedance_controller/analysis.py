"""From a run's time series to the paper's figures, a summary and a claims report (no rclpy).

The input is a :class:`RunData` on the plant step grid (from a bag or from the batch engine).
:func:`summarize` reduces it to the numbers the paper talks about, :func:`claims` confronts
them with the claims of the paper (``MODEL.md`` section 8), and :func:`write_report` writes
``summary.json``, ``report.md`` and one PNG per quantity like the paper's figures 3-20.

Figures are drawn with matplotlib's Agg canvas directly (no pyplot, no global backend
change), so this module is safe to import from nodes and tests.
"""

from dataclasses import dataclass, field
import math
from pathlib import Path

import numpy as np

__all__ = ['RunData', 'ContactSetup', 'contact_setup', 'summarize', 'claims', 'write_report',
           'tuned_comparison',
           'write_overlay', 'write_csv', 'run_columns', 'FIGURE_QUANTITIES', 'VERDICTS',
           'FINAL_FRACTION', 'SETTLE_TOLERANCE', 'STEADY_STATE_TOLERANCE',
           'TRACKING_SKIP_S', 'VIBRATION_WINDOW_S']

#: Fraction of the run (at its end) over which final values are averaged.
FINAL_FRACTION = 0.1
#: Peak-to-peak over the final window, relative to the mean, below which a run is settled.
SETTLE_TOLERANCE = 0.02
#: Relative tolerance of the eqs. 69-71 steady-state claim.
STEADY_STATE_TOLERANCE = 0.05
#: Start-up time excluded from the free-phase tracking RMS [s].
TRACKING_SKIP_S = 0.2
#: Window at the start and end of contact for the vibration peak-to-peak ratio [s].
VIBRATION_WINDOW_S = 0.5
#: Free-phase tracking RMS, relative to the travel of x_d over the free phase, that counts
#: as tracking.
TRACKING_TOLERANCE = 0.05
#: Fitted q_1 envelope growth rate [1/s] above which a run counts as unstable.
GROWTH_RATE_PER_S = 0.1
#: Verdicts a claim can get.
VERDICTS = ('holds', 'does not hold', 'not reproduced', 'not tested by this run')
#: Wall stiffness [N/m] separating the paper's soft case (a, 100) from the stiff one
#: (b, 1000): their geometric mean.
STIFF_WALL_BOUNDARY = math.sqrt(100.0 * 1000.0)

#: (attribute or mode, y label, file stem, title) of the per-quantity figures.
FIGURE_QUANTITIES = (
    ('theta', 'theta [rad]', 'theta', 'Hub angle'),
    ('theta_dot', 'theta_dot [rad/s]', 'theta_dot', 'Hub angular velocity'),
    ('q_1', 'q_1 [modal]', 'q_1', 'Vibration mode I'),
    ('q_2', 'q_2 [modal]', 'q_2', 'Vibration mode II'),
    ('x', 'x [m]', 'tip_position', 'Tip position'),
    ('force', 'f [N]', 'contact_force', 'Contact force'),
)

_SERIES = ('t', 'theta', 'theta_dot', 'tau', 'x', 'x_dot', 'force', 'u', 'x_d', 's', 'eta',
           'impedance_error')
_OPTIONAL = ('tau', 'u', 'x_d', 's', 'eta', 'impedance_error')


@dataclass
class RunData:
    """Time series of one run on the plant step grid.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Simulated time [s], strictly increasing.
    theta, theta_dot, tau : ndarray, shape (N,)
        Hub angle [rad], velocity [rad/s], torque [N m] (NaN if not recorded).
    q, q_dot : ndarray, shape (N, n_modes)
        Modal coordinates and velocities of the plant (mass-normalised modal units).
    x, x_dot : ndarray, shape (N,)
        Tip position [m] and velocity [m/s].
    force : ndarray, shape (N,)
        Contact force f >= 0 [N].
    u : ndarray, shape (N,)
        Command answering each state [rad/s^2]; NaN where none.
    x_d : ndarray, shape (N,)
        Desired tip position [m]; NaN where unknown.
    s, eta, impedance_error : ndarray, shape (N,)
        From ``controller_state``: sliding variable, impedance integral [N s], impedance
        error [N]; NaN if missing.
    events : list of dict
        Scenario events, each with ``time_s``, ``what``, ``accepted``, ``reason``.
    metadata : dict
        Run metadata; ``metadata['scenario']`` is the scenario mapping (as parsed from its
        YAML file) or a :class:`~flexlink_impedance_controller.scenario.Scenario`.
    """

    t: np.ndarray
    theta: np.ndarray
    theta_dot: np.ndarray
    q: np.ndarray
    q_dot: np.ndarray
    x: np.ndarray
    x_dot: np.ndarray
    force: np.ndarray
    tau: np.ndarray = None
    u: np.ndarray = None
    x_d: np.ndarray = None
    s: np.ndarray = None
    eta: np.ndarray = None
    impedance_error: np.ndarray = None
    events: list = field(default_factory=list)
    metadata: dict = field(default_factory=dict)

    def __post_init__(self):
        t = np.asarray(self.t, dtype=float)
        if t.ndim != 1 or t.size < 2:
            raise ValueError(f'RunData.t must be 1-D with at least 2 samples, found shape '
                             f'{t.shape}')
        if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
            raise ValueError('RunData.t must be finite and strictly increasing')
        n = t.size
        self.t = t
        for name in _SERIES[1:]:
            value = getattr(self, name)
            if value is None and name in _OPTIONAL:
                value = np.full(n, np.nan)
            value = np.asarray(value, dtype=float)
            if value.shape != (n,):
                raise ValueError(f'RunData.{name} must have shape ({n},), found {value.shape}')
            setattr(self, name, value)
        for name in ('q', 'q_dot'):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.ndim == 1 and value.size == n:
                value = value.reshape(n, 1)
            if value.ndim != 2 or value.shape[0] != n:
                raise ValueError(f'RunData.{name} must have shape ({n}, n_modes), found '
                                 f'{value.shape}')
            setattr(self, name, value)
        if self.q.shape != self.q_dot.shape:
            raise ValueError(f'RunData.q and q_dot shapes differ: {self.q.shape} and '
                             f'{self.q_dot.shape}')
        if not isinstance(self.events, list):
            raise TypeError(f'RunData.events must be a list, found {type(self.events).__name__}')
        if not isinstance(self.metadata, dict):
            raise TypeError(f'RunData.metadata must be a dict, found '
                            f'{type(self.metadata).__name__}')

    @property
    def n_modes(self):
        """Number of plant modes recorded."""
        return self.q.shape[1]

    def series(self, name):
        """A quantity by name: a field, or ``q_i`` / ``q_dot_i`` (1-based mode index)."""
        for prefix, array in (('q_dot_', self.q_dot), ('q_', self.q)):
            if name.startswith(prefix) and name[len(prefix):].isdigit():
                index = int(name[len(prefix):]) - 1
                if not 0 <= index < array.shape[1]:
                    raise KeyError(f'{name}: run has {array.shape[1]} modes')
                return array[:, index]
        if name in _SERIES:
            return getattr(self, name)
        raise KeyError(f'unknown quantity {name!r}')


# --- scenario context --------------------------------------------------------------------------

@dataclass(frozen=True)
class ContactSetup:
    """What the steady-state prediction needs.

    Attributes
    ----------
    wall_position_m, wall_stiffness_n_per_m : float
        x_wall [m], k_e [N/m] (NaN when unknown).
    contact_stiffness_n_per_m : float
        Contact-phase impedance.stiffness K [N/m] (NaN when unknown).
    contact_mass_kg, contact_damping_n_s_per_m : float
        Contact-phase M [kg] and C [N s/m] (NaN when unknown).
    desired_position_m : float
        Contact-phase x_d [m] (NaN when unknown).
    name : str
        Scenario name ('' when unknown).
    """

    wall_position_m: float = math.nan
    wall_stiffness_n_per_m: float = math.nan
    contact_stiffness_n_per_m: float = math.nan
    contact_mass_kg: float = math.nan
    contact_damping_n_s_per_m: float = math.nan
    desired_position_m: float = math.nan
    name: str = ''


def contact_setup(run):
    """Read the contact setup from ``run.metadata``.

    ``metadata['scenario']`` may be a ``Scenario``, a scenario mapping (validated with the
    scenario schema) or YAML text; keys ``wall.position``, ``wall.stiffness``,
    ``contact.impedance.stiffness``, ``contact.impedance.mass``, ``contact.impedance.damping``
    and ``contact.desired_position_m`` directly in ``metadata`` override it.
    """
    from .scenario import Scenario, scenario_from_dict
    import yaml

    values = {}
    scenario = run.metadata.get('scenario')
    if isinstance(scenario, str):
        scenario = yaml.safe_load(scenario)
    if isinstance(scenario, dict):
        scenario = scenario_from_dict(scenario, source='metadata.scenario')
    if isinstance(scenario, Scenario):
        values['name'] = scenario.name
        values['wall_position_m'] = scenario.wall_position_m
        values['wall_stiffness_n_per_m'] = scenario.wall_stiffness_n_per_m
        values['contact_stiffness_n_per_m'] = scenario.contact_value('impedance.stiffness',
                                                                     math.nan)
        values['contact_mass_kg'] = scenario.contact_value('impedance.mass', math.nan)
        values['contact_damping_n_s_per_m'] = scenario.contact_value('impedance.damping',
                                                                     math.nan)
        if scenario.contact_desired is not None:
            values['desired_position_m'] = scenario.contact_desired.position_m
    overrides = {'wall.position': 'wall_position_m', 'wall.stiffness': 'wall_stiffness_n_per_m',
                 'contact.impedance.stiffness': 'contact_stiffness_n_per_m',
                 'contact.impedance.mass': 'contact_mass_kg',
                 'contact.impedance.damping': 'contact_damping_n_s_per_m',
                 'contact.desired_position_m': 'desired_position_m'}
    for key, name in overrides.items():
        if run.metadata.get(key) is not None:
            values[name] = float(run.metadata[key])
    return ContactSetup(**values)


# --- summary -----------------------------------------------------------------------------------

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


def summarize(run, final_fraction=FINAL_FRACTION, settle_tolerance=SETTLE_TOLERANCE):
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


# --- claims ------------------------------------------------------------------------------------

def _fmt(value, unit='', digits=4):
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return 'n/a'
    return f'{value:.{digits}g}{" " + unit if unit else ""}'


def _claim(identifier, text, measured, verdict):
    assert verdict in VERDICTS
    return {'id': identifier, 'claim': text, 'measured': measured, 'verdict': verdict}


def _impedance_poles(setup):
    mass, damping, stiffness = (setup.contact_mass_kg, setup.contact_damping_n_s_per_m,
                                setup.contact_stiffness_n_per_m)
    if not all(math.isfinite(v) for v in (mass, damping, stiffness)) or mass <= 0:
        return None
    return np.roots([mass, damping, stiffness])


def _vibration_text(decay):
    if decay is None:
        return 'no contact vibration data'
    return (f'q_1 decay rate {_fmt(decay["rate_per_s"], "1/s")}, peak-to-peak first/last '
            f'{VIBRATION_WINDOW_S:g} s of contact {_fmt(decay["ptp_first"])} / '
            f'{_fmt(decay["ptp_last"])} (ratio {_fmt(decay["ptp_ratio"])})')


def claims(run, summary, compare_to=None):
    """Confront a run with the paper's claims (``MODEL.md`` section 8).

    Parameters
    ----------
    run : RunData
    summary : dict
        From :func:`summarize`.
    compare_to : dict, optional
        label -> summary of other runs; a soft-wall (k_e < 316 N/m) summary here lets the
        stiff-wall comparison claim be judged.

    Returns
    -------
    list of dict
        Each with ``id``, ``claim``, ``measured`` (text with numbers) and ``verdict`` (one of
        :data:`VERDICTS`).
    """
    result = []
    stable = summary['stable']
    contact_time = summary['contact_time_s']
    k_e = summary['wall_stiffness_n_per_m']

    # 1. free motion
    rms, travel = summary['tracking_rms_m'], summary['tracking_free_travel_m']
    text = 'Stable free motion tracking x_d (before contact)'
    if rms is None or not travel:
        result.append(_claim('free_tracking', text, 'no free-phase samples with x_d after '
                             f'{TRACKING_SKIP_S:g} s', 'not tested by this run'))
    else:
        free = run.t < (contact_time if contact_time is not None else math.inf)
        free_finite = bool(np.all(np.isfinite(run.x[free])))
        ok = free_finite and rms <= TRACKING_TOLERANCE * travel
        result.append(_claim(
            'free_tracking', text,
            f'RMS(x - x_d) = {_fmt(rms * 1e3, "mm")} from {TRACKING_SKIP_S:g} s to contact, '
            f'x_d travel {_fmt(travel * 1e3, "mm")} (tolerance '
            f'{TRACKING_TOLERANCE:.0%} of travel); state finite: {free_finite}',
            'holds' if ok else 'does not hold'))

    # 2. contact time
    text = 'Contact is reached at about t = 1.6 s (detected from the force)'
    if contact_time is None:
        result.append(_claim('contact_time', text, 'no contact in this run', 'not reproduced'))
    else:
        ok = abs(contact_time - 1.6) <= 0.1
        result.append(_claim(
            'contact_time', text,
            f'first f > 0 at {_fmt(contact_time, "s")}, switch event at '
            f'{_fmt(summary["contact_detected_time_s"], "s")} (tolerance 0.1 s)',
            'holds' if ok else 'does not hold'))

    decay = summary['vibration_decay']
    contact_text = (f'stable: {stable} ({summary["stability_reason"]}); separations after '
                    f'first contact: {summary["separations"]}; in contact at end: '
                    f'{summary["in_contact_at_end"]}; {_vibration_text(decay)}')
    soft = k_e is not None and k_e < STIFF_WALL_BOUNDARY

    # 3. case (a)
    text = 'Soft wall (case a, k_e = 100 N/m): stable contact, link vibration dies out'
    if k_e is None or not soft:
        result.append(_claim('soft_wall_contact', text,
                             f'this run has k_e = {_fmt(k_e, "N/m")}', 'not tested by this run'))
    elif contact_time is None:
        result.append(_claim('soft_wall_contact', text, 'no contact in this run',
                             'not reproduced'))
    else:
        dies = (decay is not None and decay['rate_per_s'] is not None
                and decay['rate_per_s'] > 0 and (decay['ptp_ratio'] is None
                                                 or decay['ptp_ratio'] > 1.0))
        ok = stable and summary['in_contact_at_end'] and summary['separations'] == 0 and dies
        result.append(_claim('soft_wall_contact', text, contact_text,
                             'holds' if ok else 'does not hold'))

    # 4. case (b)
    text = 'Stiff wall (case b, k_e = 1000 N/m): contact stays stable'
    stiff = k_e is not None and not soft
    if not stiff:
        result.append(_claim('stiff_wall_contact', text,
                             f'this run has k_e = {_fmt(k_e, "N/m")}', 'not tested by this run'))
    elif contact_time is None:
        result.append(_claim('stiff_wall_contact', text, 'no contact in this run',
                             'not reproduced'))
    else:
        ok = stable and summary['in_contact_at_end']
        result.append(_claim('stiff_wall_contact', text, contact_text,
                             'holds' if ok else 'does not hold'))
    text = ('Stiff wall (case b): larger vibration and larger steady-state errors than the '
            'soft wall (case a)')
    references = {label: other for label, other in (compare_to or {}).items()
                  if other.get('wall_stiffness_n_per_m') is not None
                  and other['wall_stiffness_n_per_m'] < STIFF_WALL_BOUNDARY}
    if not stiff or contact_time is None:
        result.append(_claim('stiff_wall_larger_errors', text,
                             f'this run has k_e = {_fmt(k_e, "N/m")}'
                             + ('' if contact_time is not None else ', no contact'),
                             'not tested by this run'))
    elif not references:
        result.append(_claim('stiff_wall_larger_errors', text,
                             'needs a case (a) run for comparison (pass compare_to); this run: '
                             f'{_vibration_text(decay)}; steady position error x - x_d = '
                             f'{_fmt(_position_error(summary), "m")}', 'not tested by this run'))
    else:
        label, other = next(iter(references.items()))
        vib_b, vib_a = _contact_vibration(summary), _contact_vibration(other)
        err_b, err_a = _position_error(summary), _position_error(other)
        comparable = None not in (vib_a, vib_b, err_a, err_b)
        ok = comparable and vib_b > vib_a and abs(err_b) > abs(err_a)
        result.append(_claim(
            'stiff_wall_larger_errors', text,
            f'q_1 peak-to-peak, first {VIBRATION_WINDOW_S:g} s of contact: {_fmt(vib_b)} here '
            f'vs {_fmt(vib_a)} in {label}; steady |x - x_d|: {_fmt(err_b and abs(err_b), "m")}'
            f' here vs {_fmt(err_a and abs(err_a), "m")} in {label}',
            ('holds' if ok else 'does not hold') if comparable else 'not reproduced'))

    # 5. steady state
    text = ('Steady state of eqs. 69-71: penetration K d/(K + k_e), force K k_e d/(K + k_e), '
            f'within {STEADY_STATE_TOLERANCE:.0%}')
    pen_err, force_err = summary['penetration_relative_error'], summary['force_relative_error']
    measured = (f'penetration {_fmt(summary["final_penetration_m"], "m")} vs predicted '
                f'{_fmt(summary["predicted_penetration_m"], "m")} (rel. error '
                f'{_fmt(pen_err)}); force {_fmt(summary["final_force_n"], "N")} vs predicted '
                f'{_fmt(summary["predicted_force_n"], "N")} (rel. error {_fmt(force_err)}); '
                f'K = {_fmt(summary["contact_impedance_stiffness_n_per_m"], "N/m")}, '
                f'k_e = {_fmt(k_e, "N/m")}, settled: {summary["settled"]}')
    if contact_time is None or pen_err is None or force_err is None:
        result.append(_claim('steady_state', text, measured + '; no contact or no prediction',
                             'not tested by this run' if contact_time is None
                             else 'not reproduced'))
    elif not (summary['settled'] and summary['in_contact_at_end'] and stable):
        result.append(_claim('steady_state', text, measured + '; run not at a steady state',
                             'not reproduced'))
    else:
        ok = abs(pen_err) <= STEADY_STATE_TOLERANCE and abs(force_err) <= STEADY_STATE_TOLERANCE
        result.append(_claim('steady_state', text, measured,
                             'holds' if ok else 'does not hold'))

    # 6. pole sweep
    poles = _impedance_poles(contact_setup(run))
    pole_text = ('contact impedance poles of this run: '
                 + ', '.join(f'{p.real:.4g}{p.imag:+.4g}j' for p in poles)
                 if poles is not None else 'contact impedance poles unknown')
    result.append(_claim(
        'pole_limit', 'Moving the target impedance poles left of about -20 makes contact '
        'unstable for stiff walls', pole_text + '; needs a sweep over pole locations',
        'not tested by this run'))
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


# --- output ------------------------------------------------------------------------------------

def _new_figure(rows=1, columns=1, size=(7.0, 3.5)):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    figure = Figure(figsize=size, layout='constrained')
    FigureCanvasAgg(figure)
    axes = figure.subplots(rows, columns, squeeze=False)
    return figure, axes


def _available(run, quantity):
    try:
        run.series(quantity)
    except KeyError:
        return False
    return True


def _draw(axis, runs, quantity, label_y, title, contact_times, wall=None):
    for label, run in runs.items():
        axis.plot(run.t, run.series(quantity), label=label or quantity, linewidth=1.0)
        if quantity == 'x' and np.any(np.isfinite(run.x_d)):
            axis.plot(run.t, run.x_d, linestyle='--', linewidth=0.8,
                      label=f'x_d {label}'.strip())
    if quantity == 'x' and wall is not None and math.isfinite(wall):
        axis.axhline(wall, color='k', linewidth=0.8, linestyle=':', label='wall')
    for index, time in enumerate(contact_times):
        axis.axvline(time, color='tab:red', linewidth=0.8, linestyle='-.',
                     label='contact' if index == 0 else None)
    axis.set_xlabel('t [s]')
    axis.set_ylabel(label_y)
    axis.set_title(title)
    axis.grid(True, linewidth=0.3)
    if axis.get_legend_handles_labels()[0]:
        axis.legend(fontsize='small')


def _contact_times(runs):
    times = []
    for run in runs.values():
        contact = np.flatnonzero(run.force > 0.0)
        if contact.size:
            times.append(float(run.t[contact[0]]))
    return sorted(set(times))


def _write_figures(run_dir, runs, prefix, title_suffix):
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    contact_times = _contact_times(runs)
    walls = [contact_setup(r).wall_position_m for r in runs.values()]
    wall = walls[0] if walls else None
    paths = {}
    available = [q for q in FIGURE_QUANTITIES
                 if all(_available(r, q[0]) for r in runs.values())]
    for quantity, label_y, stem, title in available:
        figure, axes = _new_figure()
        _draw(axes[0, 0], runs, quantity, label_y, title + title_suffix, contact_times, wall)
        path = run_dir / f'{prefix}{stem}.png'
        figure.savefig(path, dpi=120)
        paths[stem] = path
    figure, axes = _new_figure(3, 2, size=(12.0, 10.0))
    for axis, (quantity, label_y, stem, title) in zip(axes.flat, FIGURE_QUANTITIES):
        if (quantity, label_y, stem, title) in available:
            _draw(axis, runs, quantity, label_y, title, contact_times, wall)
        else:
            axis.text(0.5, 0.5, f'{quantity}: not recorded', ha='center', va='center')
            axis.set_axis_off()
    figure.suptitle('Overview' + title_suffix)
    path = run_dir / f'{prefix}overview.png'
    figure.savefig(path, dpi=100)
    paths['overview'] = path
    return paths


def _report_text(summary, claim_list, figures):
    lines = [f'# Run report: {summary.get("scenario") or "unnamed run"}', '']
    gaps = summary.get('data_gaps_s') or []
    if gaps:
        ranges = ', '.join(f'{start:.3f} to {end:.3f} s' for start, end in gaps)
        lines += [f'**Incomplete data: the verdicts below are on a bag with plant steps '
                  f'missing ({ranges}).**', '']
    lines += ['## Claims of the paper', '', '| claim | measured | verdict |', '|---|---|---|']
    for claim in claim_list:
        measured = claim['measured'].replace('|', '/')
        lines.append(f'| {claim["claim"]} | {measured} | **{claim["verdict"]}** |')
    keys = ('steps', 'duration_s', 'contact_time_s', 'contact_detected_time_s', 'separations',
            'final_penetration_m', 'predicted_penetration_m', 'penetration_relative_error',
            'final_force_n', 'predicted_force_n', 'force_relative_error', 'settled',
            'tracking_rms_m', 'max_abs_command', 'stable', 'stability_reason')
    lines += ['', '## Key numbers', '', '| quantity | value |', '|---|---|']
    for key in keys:
        value = summary.get(key)
        text = _fmt(value, digits=6) if isinstance(value, float) else str(value)
        lines.append(f'| {key} | {text} |')
    decay = summary.get('vibration_decay')
    if decay:
        lines.append(f'| vibration_decay | {_vibration_text(decay)} |')
    lines += ['', 'Final values are means over the last '
              f'{_fmt(summary.get("final_window_s"), "s")} of the run. Predictions use '
              'K d/(K + k_e) and K k_e d/(K + k_e) with d = x_d - x_wall (MODEL.md section 5).',
              '', '## Figures', '']
    lines += [f'- [{stem}]({path.name})' for stem, path in figures.items()]
    return '\n'.join(lines) + '\n'


def _run_scenario(run):
    """The run's scenario as a ``Scenario`` (None when the metadata has none)."""
    from .scenario import Scenario, scenario_from_dict
    import yaml

    scenario = run.metadata.get('scenario')
    if isinstance(scenario, str):
        scenario = yaml.safe_load(scenario)
    if isinstance(scenario, dict):
        scenario = scenario_from_dict(scenario, source='metadata.scenario')
    return scenario if isinstance(scenario, Scenario) else None


def _comparison_numbers(run, summary):
    decay = summary.get('vibration_decay') or {}
    force = run.force[np.isfinite(run.force)]
    return {'separations': summary['separations'],
            'q1_decay_rate_per_s': decay.get('rate_per_s'),
            'max_abs_command': summary['max_abs_command'],
            'peak_force_n': float(np.max(force)) if force.size else None,
            'final_force_n': summary['final_force_n'],
            'predicted_force_n': summary['predicted_force_n'],
            'force_relative_error': summary['force_relative_error'],
            'stable': summary['stable']}


def tuned_comparison(run: 'RunData', summary: dict):
    """Paper rule against the tuned design of a run on a tuned scenario.

    A scenario is tuned when its free gains set ``vibration.poles``. The same scenario with
    ``vibration.poles`` removed from both gain sets (the paper's rule -alpha_v zeta_i omega_i
    +/- j omega_i) and ``validation.contact_stiffness`` back at its default (the paper's
    design fails a 10,000 N/m check) is run by the batch engine for the run's duration, and
    both are reduced to separations, q_1 decay rate, max |u|, peak and final force. Plant
    ``--set`` overrides of the run are not repeated (the scenario's plant section is).

    Parameters
    ----------
    run : RunData
        The run of the tuned scenario.
    summary : dict
        Its :func:`summarize` result.

    Returns
    -------
    dict or None
        ``vibration_poles``, ``tuned`` and ``paper_rule`` numbers (``paper_rule`` holds
        ``error`` when its run failed); None when the run's scenario is not tuned.
    """
    from .scenario import scenario_from_dict

    scenario = _run_scenario(run)
    poles = list(scenario.free_gains.get('vibration.poles') or ()) if scenario else []
    if scenario is None or poles in ([], [0.0]):
        return None
    document = dict(scenario.document)
    for phase in ('free', 'contact'):
        if isinstance(document.get(phase), dict) and document[phase].get('gains'):
            section = dict(document[phase])
            section['gains'] = {k: v for k, v in section['gains'].items()
                                if k not in ('vibration.poles', 'validation.contact_stiffness')}
            document[phase] = section
    document['duration'] = max(float(run.t[-1] - run.t[0]), 1e-3)
    paper = scenario_from_dict(document, source=f'{scenario.source} (paper rule)')
    result = {'vibration_poles': list(scenario.free_gains['vibration.poles']),
              'tuned': _comparison_numbers(run, summary)}
    try:
        from .batch import run_batch

        other = run_batch(paper).run
        result['paper_rule'] = _comparison_numbers(other, summarize(other))
    except (ValueError, RuntimeError, ArithmeticError) as error:
        result['paper_rule'] = {'error': str(error)}
    return result


def _comparison_text(comparison):
    rows = (('separations after first contact', 'separations', '{}'),
            ('q_1 decay rate in contact [1/s]', 'q1_decay_rate_per_s', '{:.4g}'),
            ('max abs(u) [rad/s^2]', 'max_abs_command', '{:.4g}'),
            ('peak force [N]', 'peak_force_n', '{:.4g}'),
            ('final force [N]', 'final_force_n', '{:.6g}'),
            ('eqs. 69-71 force [N]', 'predicted_force_n', '{:.6g}'),
            ('force relative error', 'force_relative_error', '{:.2e}'),
            ('stable', 'stable', '{}'))
    tuned, paper = comparison['tuned'], comparison['paper_rule']
    poles = comparison['vibration_poles']
    lines = ['', '## Paper rule against the tuned design', '',
             'Tuned vibration poles: ' + ', '.join(
                 f'{poles[i]:g} +/- {abs(poles[i + 1]):g}j' for i in range(0, len(poles), 2))
             + '; paper rule: -alpha_v zeta_i omega_i +/- j omega_i (same scenario without '
             'vibration.poles and with the default validation walls, batch engine, same '
             'duration).', '',
             '| quantity | paper rule | tuned |', '|---|---|---|']
    for label, key, spec in rows:
        def cell(numbers):
            value = numbers.get(key)
            if value is None:
                return numbers.get('error', 'n/a') if key == 'separations' else 'n/a'
            return spec.format(value)
        lines.append(f'| {label} | {cell(paper)} | {cell(tuned)} |')
    return lines


def write_report(run_dir, run, summary, claim_list, comparison='auto'):
    """Write ``report.md`` and the figures of one run (``summary.json`` has its own writer,
    :func:`flexlink_impedance_controller.runfolder.write_summary`).

    Parameters
    ----------
    run_dir : str or path-like
        Output directory (created if missing).
    run : RunData
    summary : dict
        From :func:`summarize`.
    claim_list : list of dict
        From :func:`claims`.
    comparison : 'auto', dict or None
        Paper rule against tuned design (:func:`tuned_comparison`): ``'auto'`` computes it
        when the run's scenario is tuned, None leaves it out.

    Returns
    -------
    dict
        name -> path of every file written.
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    if isinstance(comparison, str):
        if comparison != 'auto':
            raise ValueError(f"comparison must be 'auto', a dict or None, found {comparison!r}")
        comparison = tuned_comparison(run, summary)
    figures = _write_figures(run_dir, {'': run}, '', '')
    paths = {'report': run_dir / 'report.md'}
    text = _report_text(summary, claim_list, figures)
    if comparison is not None:
        text += '\n'.join(_comparison_text(comparison)) + '\n'
    paths['report'].write_text(text)
    paths.update(figures)
    return paths


def write_overlay(run_dir, runs):
    """Overlay several runs (case c: two contact stiffnesses) on the same axes.

    Parameters
    ----------
    run_dir : str or path-like
    runs : dict
        label -> RunData, at least one.

    Returns
    -------
    dict
        stem -> path of the ``overlay_*.png`` files written.
    """
    if not isinstance(runs, dict) or not runs:
        raise ValueError('runs must be a non-empty dict label -> RunData')
    for label, run in runs.items():
        if not isinstance(run, RunData):
            raise TypeError(f'runs[{label!r}] must be RunData, found {type(run).__name__}')
    return _write_figures(run_dir, {str(k): v for k, v in runs.items()}, 'overlay_',
                          ' (' + ', '.join(str(k) for k in runs) + ')')


def run_columns(run):
    """The run's time series as a column dict for :func:`write_csv`."""
    columns = {name: getattr(run, name) for name in _SERIES}
    columns['q'] = run.q
    columns['q_dot'] = run.q_dot
    return columns


def write_csv(run_dir, tables):
    """Write one CSV file per table.

    Parameters
    ----------
    run_dir : str or path-like
    tables : dict
        file stem -> dict column name -> 1-D array (2-D arrays become ``name_1..name_n``);
        all columns of a table have the same length.

    Returns
    -------
    dict
        stem -> path written.
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    paths = {}
    for stem, columns in tables.items():
        names, arrays = [], []
        for name, values in columns.items():
            values = np.asarray(values, dtype=float)
            if values.ndim == 1:
                names.append(name)
                arrays.append(values)
            elif values.ndim == 2:
                for i in range(values.shape[1]):
                    names.append(f'{name}_{i + 1}')
                    arrays.append(values[:, i])
            else:
                raise ValueError(f'{stem}.{name}: expected a 1-D or 2-D array, found '
                                 f'{values.ndim}-D')
        lengths = {a.size for a in arrays}
        if len(lengths) > 1:
            raise ValueError(f'{stem}: columns have different lengths {sorted(lengths)}')
        path = run_dir / f'{stem}.csv'
        data = np.column_stack(arrays) if arrays else np.empty((0, 0))
        np.savetxt(path, data, delimiter=',', header=','.join(names), comments='',
                   fmt='%.10g')
        paths[stem] = path
    return paths
