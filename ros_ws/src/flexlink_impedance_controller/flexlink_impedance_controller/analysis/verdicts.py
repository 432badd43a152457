"""The verdicts of a run, defined once: diverged, growing, limit cycle, stable, settled, and the
decay rate of each mode (no rclpy).

Each definition is a function of the run's arrays with its tolerance a named parameter (the
module constants below). ``docs/analysis.md`` states the definitions and derives the envelope
estimator and its confidence interval; :func:`~.metrics.summarize` writes the results to
``summary.json``, :mod:`.claims` judges the paper's claims with them, and ``report.md`` and
the sweeps show them.

- **diverged** (:func:`plant_stop`): the plant stopped on ``state.max_abs`` or a non-finite
  state;
- **growing** (:func:`envelope_fit`): the peak-to-peak envelope of a mode (or of the tip) over
  the second half of the phase grows faster than :data:`GROWTH_TOLERANCE_PER_S`, with the
  lower end of its :data:`CONFIDENCE` interval above zero;
- **limit cycle / chattering** (:func:`assess_phase`): bounded, but contact is lost at least
  :data:`LIMIT_CYCLE_SEPARATIONS` times in the final window;
- **stable**: none of the above over the phase judged, the tip's envelope resolved (else
  **not resolved**: too short to judge);
- **settled** (:func:`settle_check`): in contact over the whole final window with force and
  penetration within :data:`SETTLE_TOLERANCE` of the equilibrium of eqs. 69-71 at every
  sample;
- **decay rate** (:attr:`EnvelopeFit.decay_rate_per_s`): minus the envelope's growth rate,
  so positive means decaying, from the same fit as *growing* (never positive while the
  envelope grows).
"""

from dataclasses import dataclass
from enum import Enum
import functools
import math
import warnings
from typing import Any, Iterable, Optional, TYPE_CHECKING

import numpy as np
from scipy import stats
from scipy.signal import find_peaks

from flexlink_msgs_py.contract import PlantEvent

if TYPE_CHECKING:
    from flexlink_impedance_controller.runs.data import RunData

__all__ = ['Trend', 'Stability', 'EnvelopeFit', 'envelope_fit', 'oscillation',
           'peak_to_peak_points', 'plant_stop', 'run_extent',
           'final_window', 'FinalWindow', 'phase_bounds', 'assess_phase', 'PhaseAssessment',
           'worst', 'run_stability', 'SEVERITY', 'UNSTABLE',
           'predicted_equilibrium', 'settle_check', 'CONFIDENCE', 'GROWTH_TOLERANCE_PER_S',
           'MIN_POINTS', 'MIN_PERIODS', 'EXTREMUM_SPACING', 'SMOOTHING', 'MONOTONE_SCATTER',
           'AMPLITUDE_FLOOR', 'FIT_FRACTION',
           'NEIGHBOUR_INFLATION', 'FINAL_FRACTION', 'LIMIT_CYCLE_SEPARATIONS',
           'SETTLE_TOLERANCE']

#: Two-sided confidence level of the growth-rate interval.
CONFIDENCE = 0.95
#: Envelope growth rate [1/s] below which growth (or decay) is not called, even when it is
#: beyond the noise: 1 % per second, a 50 % change over a 40 s run.
GROWTH_TOLERANCE_PER_S = 0.01
#: Fewest peak-to-peak points an envelope fit uses (2 per period: 2.5 periods).
MIN_POINTS = 5
#: Fewest periods of its dominant oscillation a span must hold for a frequency estimate.
MIN_PERIODS = 3.0
#: Least spacing of two maxima (or two minima), in periods of the dominant oscillation: a
#: noise extremum half a period from its true neighbour of the other kind is not kept.
EXTREMUM_SPACING = 0.75
#: Width of the moving average the extrema are taken on, in periods (noise on the samples
#: would otherwise push every extremum outwards).
SMOOTHING = 0.125
#: Peak-to-peak amplitudes below this fraction of the signal's largest magnitude over the span
#: are "at rest" (six orders of magnitude above double-precision rounding).
AMPLITUDE_FLOOR = 1e-10
#: The envelope is fitted over this last fraction of the phase (the first half holds the
#: transient of entering it: the impact, the gain switch).
FIT_FRACTION = 0.5
#: Standard-error factor for neighbouring peak-to-peak points sharing extrema: sqrt(1 + 2
#: (2/3 + 1/6)) (``docs/analysis.md``, "Confidence").
NEIGHBOUR_INFLATION = math.sqrt(8.0 / 3.0)
#: Largest residual standard deviation of ln |y'| about its line for a signal without an
#: oscillation to count as an exponential settling (or growth).
MONOTONE_SCATTER = 0.05
#: Fraction of the run's duration, at its end, that makes the final window.
FINAL_FRACTION = 0.1
#: Separations (contact lost) in the final window from which a bounded contact phase is a
#: limit cycle (chattering), not stable contact.
LIMIT_CYCLE_SEPARATIONS = 1
#: Largest deviation of force and penetration from the eqs. 69-71 equilibrium, relative to
#: it, at every sample of the final window of a settled run.
SETTLE_TOLERANCE = 0.02


class Trend(str, Enum):
    """What the envelope of one signal does over the fitted span (the value is the text)."""

    GROWING = 'growing'
    DECAYING = 'decaying'
    #: Bounded: neither growth nor decay beyond the noise and the tolerance.
    STEADY = 'no trend'
    #: No oscillation above :data:`AMPLITUDE_FLOOR`.
    AT_REST = 'at rest'
    #: Fewer than :data:`MIN_PERIODS` periods or :data:`MIN_POINTS` points: not judged.
    NOT_RESOLVED = 'not resolved'


class Stability(str, Enum):
    """The verdict on a phase or a run (the value is the text of ``summary.json``)."""

    STABLE = 'stable'
    #: Neither diverged, growing nor a limit cycle, but the tip's envelope is not resolved
    #: (the phase holds fewer than :data:`MIN_PERIODS` periods of it): not judged stable.
    NOT_RESOLVED = 'not resolved'
    LIMIT_CYCLE = 'limit cycle'
    GROWING = 'growing'
    DIVERGED = 'diverged'


#: Severity order of :class:`Stability`, least first.
SEVERITY = (Stability.STABLE, Stability.NOT_RESOLVED, Stability.LIMIT_CYCLE,
            Stability.GROWING, Stability.DIVERGED)
#: The verdicts that say the phase is not stable.
UNSTABLE = (Stability.LIMIT_CYCLE, Stability.GROWING, Stability.DIVERGED)


def worst(verdicts: Iterable[Stability]) -> Stability:
    """The most severe of ``verdicts`` (:attr:`Stability.STABLE` for none)."""
    verdicts = [Stability(v) for v in verdicts]
    return max(verdicts, key=SEVERITY.index, default=Stability.STABLE)


def run_stability(verdicts: Iterable[Stability | str]) -> Stability:
    """A run's verdict from its phases' verdicts, in order: the most severe of them that is
    not stable (:data:`UNSTABLE`), else the last phase's (stable or not resolved)."""
    verdicts = [Stability(v) for v in verdicts]
    unstable = [v for v in verdicts if v in UNSTABLE]
    if unstable:
        return worst(unstable)
    return verdicts[-1] if verdicts else Stability.NOT_RESOLVED


@dataclass(frozen=True)
class EnvelopeFit:
    """The envelope of one signal over a span: ``ln ptp(t) = a + g t``, fitted.

    Attributes
    ----------
    trend : Trend
    growth_rate_per_s : float or None
        g [1/s]: positive when the envelope grows; None when not resolved.
    growth_rate_ci_per_s : (float, float) or None
        Its :data:`CONFIDENCE` interval [1/s].
    frequency_hz : float or None
        The dominant frequency the extrema were searched with [Hz].
    points : int
        Peak-to-peak points in the fit.
    fit_span_s : (float, float) or None
        Times of the first and last point fitted [s].
    ptp_start, ptp_end : float or None
        The fitted envelope (peak to peak) at the first and last point, in the signal's unit.
    scatter : float or None
        Residual standard deviation of ln ptp about the fit [-].
    """

    trend: Trend
    growth_rate_per_s: Optional[float] = None
    growth_rate_ci_per_s: Optional[tuple] = None
    frequency_hz: Optional[float] = None
    points: int = 0
    fit_span_s: Optional[tuple] = None
    ptp_start: Optional[float] = None
    ptp_end: Optional[float] = None
    scatter: Optional[float] = None

    @property
    def decay_rate_per_s(self) -> Optional[float]:
        """Decay rate [1/s], positive = decaying: minus :attr:`growth_rate_per_s`."""
        return None if self.growth_rate_per_s is None else -self.growth_rate_per_s

    @property
    def decay_rate_ci_per_s(self) -> Optional[tuple]:
        """The :data:`CONFIDENCE` interval of :attr:`decay_rate_per_s` [1/s]."""
        if self.growth_rate_ci_per_s is None:
            return None
        low, high = self.growth_rate_ci_per_s
        return (-high, -low)

    def as_dict(self) -> dict:
        """JSON-ready: the decay rate and its interval (positive = decaying), the trend."""
        def plain(pair):
            return None if pair is None else [float(pair[0]), float(pair[1])]
        return {'trend': self.trend.value, 'decay_rate_per_s': self.decay_rate_per_s,
                'decay_rate_ci_per_s': plain(self.decay_rate_ci_per_s),
                'frequency_hz': self.frequency_hz, 'points': self.points,
                'fit_span_s': plain(self.fit_span_s), 'ptp_start': self.ptp_start,
                'ptp_end': self.ptp_end, 'scatter': self.scatter}

    def text(self) -> str:
        """The trend and its rate in words (for reasons and the report)."""
        if self.growth_rate_per_s is None:
            return self.trend.value
        assert self.growth_rate_ci_per_s is not None  # fitted together with the rate
        low, high = self.growth_rate_ci_per_s
        if self.growth_rate_per_s > 0:
            word, rate, low, high = 'grows', self.growth_rate_per_s, low, high
        else:
            word, rate, low, high = 'decays', -self.growth_rate_per_s, -high, -low
        return (f'{self.trend.value}: {word} at {rate:.3g} 1/s ({CONFIDENCE:.0%} CI {low:.3g} '
                f'to {high:.3g} 1/s, {self.points} points)')


@functools.lru_cache(maxsize=64)
def _hanning(size):
    """``np.hanning(size)``, kept per size (read-only: the same array for every caller)."""
    window = np.hanning(size)
    window.flags.writeable = False
    return window


def _read_only(array):
    array.flags.writeable = False
    return array


class _SpanTimes:
    """What :func:`_dominant_period` computes from the times alone, computed once for the
    signals that share them (the signals of one phase).

    The same operations as ``np.polyfit(centred, y, 1)`` on the times' side (its copy of
    ``x``, ``np.vander``, the column scale, ``rcond``) and as the spectrum's window,
    frequencies and bands; :meth:`trend_residual` does the rest of ``np.polyfit`` and
    ``np.polyval`` for one signal, in their order. Built lazily, in the order
    :func:`_dominant_period` needs its parts.
    """

    def __init__(self, t):
        self.t = t
        self.span = float(t[-1] - t[0])
        self.step = self.span / (t.size - 1)
        self.centred = _read_only(t - t[0])
        self._design = None
        self._bands = {}

    def _polyfit_design(self):
        if self._design is None:
            # np.polyfit(x, y, 1) up to its lstsq: x + 0.0, vander, column scale, rcond.
            x = self.centred + 0.0
            lhs = np.vander(x, 2)
            scale = np.sqrt((lhs * lhs).sum(axis=0))
            lhs /= scale
            self._design = (_read_only(lhs), _read_only(scale), len(x) * np.finfo(x.dtype).eps)
        return self._design

    def trend_residual(self, y):
        """``y - np.polyval(np.polyfit(centred, y, 1), centred)``, bit for bit."""
        lhs, scale, rcond = self._polyfit_design()
        rhs = np.asarray(y) + 0.0
        coefficients, _, rank, _ = np.linalg.lstsq(lhs, rhs, rcond)
        coefficients = (coefficients.T / scale).T
        if rank != 2:
            warnings.warn('Polyfit may be poorly conditioned', np.exceptions.RankWarning,
                          stacklevel=3)
        fitted = np.zeros_like(self.centred)  # np.polyval's Horner loop
        for coefficient in coefficients:
            fitted = fitted * self.centred + coefficient
        return y - fitted

    def bands(self, min_periods):
        """``(size, window, frequencies, read, band, slower)`` of the spectrum: its FFT size,
        the Hann window, the frequencies [Hz], the slice of it read, and within that slice the
        indices of the search band and of the slower oscillations (1 to ``min_periods``
        periods in the span)."""
        found = self._bands.get(min_periods)
        if found is None:
            span, step = self.span, self.step
            size = 1 << int(math.ceil(math.log2(4 * self.t.size)))
            frequencies = _read_only(np.fft.rfftfreq(size, step))
            band = np.flatnonzero((frequencies >= min_periods / span)
                                  & (frequencies <= 0.125 / step))
            slower = np.flatnonzero((frequencies >= 1.0 / span)
                                    & (frequencies < min_periods / span))
            used = np.concatenate([band, slower])
            read = slice(int(used.min()), int(used.max()) + 1) if used.size else slice(0, 0)
            found = self._bands[min_periods] = (
                size, _hanning(self.t.size), frequencies, read,
                _read_only(band - read.start), _read_only(slower - read.start))
        return found


def _dominant_period(t, y, floor, min_periods, times=None):
    """Period [s] of the largest spectral peak of ``y`` minus its linear trend, or None.

    The search band holds at least ``min_periods`` periods in the span and at least 8 samples
    per period. None when the peak is at the band's low edge (a trend, not an oscillation) or
    a slower oscillation (1 to ``min_periods`` periods in the span) is larger. ``times``: the
    :class:`_SpanTimes` of ``t`` when the caller keeps it for several signals.
    """
    if times is None:
        times = _SpanTimes(t)
    residual = times.trend_residual(y)
    if not np.ptp(residual) > floor:
        return None
    size, window, frequencies, read, band, slower = times.bands(min_periods)
    if band.size < 3:
        return None
    # |X| of the bins read only (np.abs is taken element by element).
    spectrum = np.abs(np.fft.rfft(residual * window, size)[read])
    peak = band[int(np.argmax(spectrum[band]))]
    if peak == band[0]:
        return None
    # An oscillation of 1 to min_periods periods in the span that is larger than the peak
    # dominates the signal: what the band shows is not its envelope.
    if slower.size and spectrum[slower].max() > spectrum[peak]:
        return None
    return 1.0 / float(frequencies[read.start + peak])


def _alternating_extrema(y, distance):
    """Indices of maxima and minima of ``y`` (at least ``distance`` samples between two of a
    kind, the larger kept), in order and alternating: of two of a kind in a row the more
    extreme is kept (the first of equal ones).

    Of each run of extrema of one kind, the first whose ``sign * y`` is the run's maximum: what
    walking the run and keeping an extremum only when strictly more extreme than the one kept
    gives, without the walk.
    """
    maxima, _ = find_peaks(y, distance=distance)
    minima, _ = find_peaks(-y, distance=distance)
    order = np.argsort(np.concatenate([maxima, minima]), kind='stable')
    indices = np.concatenate([maxima, minima])[order]
    signs = np.concatenate([np.ones(maxima.size), -np.ones(minima.size)])[order]
    if indices.size == 0:
        return np.array([], dtype=int)
    new_run = np.empty(indices.size, dtype=bool)
    new_run[0] = True
    np.not_equal(signs[1:], signs[:-1], out=new_run[1:])
    starts = np.flatnonzero(new_run)
    run = np.cumsum(new_run) - 1
    extremeness = signs * y[indices]
    best = np.maximum.reduceat(extremeness, starts)
    candidates = np.flatnonzero(extremeness == best[run])
    first = np.empty(candidates.size, dtype=bool)
    first[0] = True
    np.not_equal(run[candidates[1:]], run[candidates[:-1]], out=first[1:])
    return indices[candidates[first]].astype(int)


def _moving_average(t, y, width):
    """Centred moving average of ``width`` samples: ``(t, average)`` on the samples it
    covers whole (``width // 2`` lost at the start, the rest at the end)."""
    if width >= t.size:
        return t[:0], y[:0]
    total = np.concatenate(([0.0], np.cumsum(y)))
    average = (total[width:] - total[:-width]) / width
    offset = width // 2
    return t[offset:offset + average.size], average


def oscillation(t: np.ndarray, y: np.ndarray, period: float) -> tuple[np.ndarray, np.ndarray]:
    """``y`` minus its centred moving average over one ``period``: ``(t, residual)``.

    The average over one period removes the oscillation at that period and keeps the drift
    of the mean (to second order in its curvature), so the residual is the oscillation about
    a moving mean. Half a period is lost at each end.
    """
    step = float(t[-1] - t[0]) / (t.size - 1)
    width = max(1, int(round(period / step)))
    times, average = _moving_average(t, y, width)
    offset = width // 2
    return times, y[offset:offset + average.size] - average


def _swings(t, y, period):
    step = float(t[-1] - t[0]) / (t.size - 1)
    # Smoothed over SMOOTHING periods: noise on the samples shrinks by sqrt(width), every
    # oscillation at the period by the same factor (which the log-linear fit does not see).
    width = max(1, int(round(SMOOTHING * period / step)))
    gain = 1.0
    if width > 1:
        t, y = _moving_average(t, y, width)
        if t.size < 3:
            return np.empty(0), np.empty(0)
        # The average's gain at the period (a sinc): the peak-to-peak is reported unsmoothed.
        angle = math.pi * width * step / period
        gain = math.sin(angle) / angle
    extrema = _alternating_extrema(y, max(1, int(EXTREMUM_SPACING * period / step)))
    if extrema.size < 3:
        return np.empty(0), np.empty(0)
    values = y[extrema]
    ptp = np.abs(values[1:-1] - 0.5 * (values[:-2] + values[2:])) / gain
    return t[extrema[1:-1]], ptp


def peak_to_peak_points(t: np.ndarray, y: np.ndarray, period: float, min_points: int = MIN_POINTS
                        ) -> tuple[np.ndarray, np.ndarray]:
    """The envelope sampled at the extrema: ``(times, peak-to-peak)``.

    At each interior extremum k, ``|r_k - (r_{k-1} + r_{k+1}) / 2|``: the swing from the mean
    of the two neighbouring opposite extrema, which a linear drift of the mean does not
    change. ``r`` is the :func:`oscillation` of ``y`` (a curved drift removed too) when that
    leaves at least ``2 min_points`` points, else ``y`` itself (a span of a few periods).
    """
    t_residual, residual = oscillation(t, y, period)
    if t_residual.size >= 3:
        times, ptp = _swings(t_residual, residual, period)
        if times.size >= 2 * min_points:
            return times, ptp
    return _swings(t, y, period)


def envelope_fit(t: Any, y: Any, growth_tolerance: float = GROWTH_TOLERANCE_PER_S,
                 confidence: float = CONFIDENCE, fit_fraction: float = FIT_FRACTION,
                 min_points: int = MIN_POINTS, floor: float = AMPLITUDE_FLOOR) -> EnvelopeFit:
    """Fit the growth rate of the oscillation envelope of ``y`` (``docs/analysis.md``).

    The dominant period comes from the spectrum (of the last ``fit_fraction`` of the span, else
    of the whole span); the envelope is sampled at the extrema (:func:`peak_to_peak_points`),
    points below ``floor`` times ``max |y|`` are dropped, and ln ptp is fitted by least
    squares against t over the last ``fit_fraction`` of the span (at least ``min_points``
    points, the last ones).

    Parameters
    ----------
    t : array_like, shape (N,)
        Time [s], uniformly spaced (one gap-free stretch of the step grid).
    y : array_like, shape (N,)
        The signal, finite.
    growth_tolerance : float
        |rate| [1/s] below which no trend is called.
    confidence : float
        Level of the two-sided interval, in (0, 1).
    fit_fraction : float
        Last fraction of the span fitted, in (0, 1].
    min_points : int
        Fewest points fitted (>= 3).
    floor : float
        Amplitude floor relative to ``max |y|``.

    Returns
    -------
    EnvelopeFit
        :attr:`Trend.GROWING` when the interval's low end is above 0 and the rate above
        ``growth_tolerance``; :attr:`Trend.DECAYING` for the mirror case; else
        :attr:`Trend.STEADY`, or :attr:`Trend.AT_REST` / :attr:`Trend.NOT_RESOLVED`
        without a fit.
    """
    return _envelope_fit(t, y, None, growth_tolerance, confidence, fit_fraction, min_points,
                         floor)


class _SharedTimes:
    """What the envelope fits of signals on one time array ``t`` derive from the times alone
    (:func:`assess_phase`: the signals of a phase): the fitted part's mask and the
    :class:`_SpanTimes` of each span searched, per prefix ``t[:stop]`` (a signal that came to
    rest is fitted on a prefix)."""

    def __init__(self, t):
        self.t = np.asarray(t, dtype=float)
        self.finite = bool(np.all(np.isfinite(self.t)))
        self._store: dict = {}

    def late(self, stop, fit_fraction):
        """``(mask, count, t[:stop][mask])`` of the last ``fit_fraction`` of ``t[:stop]``."""
        key = ('late mask', stop, fit_fraction)
        found = self._store.get(key)
        if found is None:
            found = self._store[key] = _late_part(self.t[:stop], fit_fraction)
        return found

    def span_times(self, what, stop, fit_fraction, t):
        """The :class:`_SpanTimes` of ``t``: ``t[:stop]`` (``what`` 'whole'), its late part
        ('late') or ``t[1:stop]`` ('difference')."""
        key = (what, stop, fit_fraction if what == 'late' else None)
        found = self._store.get(key)
        if found is None:
            found = self._store[key] = _SpanTimes(t)
        return found


def _late_part(t, fit_fraction):
    late = t >= t[-1] - fit_fraction * (t[-1] - t[0])
    return _read_only(late), int(np.count_nonzero(late)), _read_only(t[late])


def _envelope_fit(t, y, shared, growth_tolerance=GROWTH_TOLERANCE_PER_S,
                  confidence=CONFIDENCE, fit_fraction=FIT_FRACTION, min_points=MIN_POINTS,
                  floor=AMPLITUDE_FLOOR):
    """:func:`envelope_fit`; ``shared``: the :class:`_SharedTimes` of ``t`` (or None), kept
    by the caller for several signals on the same times."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.ndim != 1 or y.shape != t.shape:
        raise ValueError(f't and y must be 1-D of one length, found shapes {t.shape} and '
                         f'{y.shape}')
    if not (0.0 < confidence < 1.0):
        raise ValueError(f'confidence must be in (0, 1), found {confidence!r}')
    if not (0.0 < fit_fraction <= 1.0):
        raise ValueError(f'fit_fraction must be in (0, 1], found {fit_fraction!r}')
    if min_points < 3:
        raise ValueError(f'min_points must be >= 3, found {min_points!r}')
    if t.size < 16:
        return EnvelopeFit(Trend.NOT_RESOLVED)
    finite_t = shared.finite if shared is not None else bool(np.all(np.isfinite(t)))
    if not (finite_t and np.all(np.isfinite(y))):
        raise ValueError('envelope_fit needs finite t and y')
    # max |y| and np.ptp(y) from one maximum and one minimum (both exact).
    highest, lowest = float(np.max(y)), float(np.min(y))
    scale = max(highest, -lowest)
    level = floor * scale
    if not scale > 0.0 or not highest - lowest > level:
        return EnvelopeFit(Trend.AT_REST)
    # A signal that came to rest (within the floor of its last value) is judged on its
    # motion before that.
    moving = np.flatnonzero(np.abs(y - y[-1]) > level)
    if moving.size == 0:  # within the floor of its last value throughout (ptp up to 2 floors)
        return EnvelopeFit(Trend.AT_REST)
    stop = t.size
    if moving[-1] + 1 < t.size and moving[-1] + 1 >= 16:
        stop = int(moving[-1]) + 1
        t, y = t[:stop], y[:stop]
    late, late_count, t_late = shared.late(stop, fit_fraction) if shared is not None \
        else _late_part(t, fit_fraction)

    def span_times(what, times):
        return shared.span_times(what, stop, fit_fraction, times) if shared is not None \
            else None

    # The period: from the fitted part, else the whole span, else the whole span's first
    # difference (whose spectrum a slow drift of the mean does not dominate).
    period = None
    y_late = None
    if late_count >= 16:
        y_late = y[late]
        period = _dominant_period(t_late, y_late, level, MIN_PERIODS,
                                  span_times('late', t_late))
    if period is None:
        period = _dominant_period(t, y, level, MIN_PERIODS, span_times('whole', t))
    if period is None:
        difference = np.diff(y)
        period = _dominant_period(t[1:], difference, floor * float(np.max(np.abs(difference))),
                                  MIN_PERIODS, span_times('difference', t[1:]))
    if period is None:
        if y_late is None:
            y_late = y[late]
        if not np.ptp(y_late) > level:
            return EnvelopeFit(Trend.AT_REST)  # settled without an oscillation
        return _monotone_fit(t_late, y_late, growth_tolerance, confidence, min_points)
    times, ptp = peak_to_peak_points(t, y, period, min_points)
    frequency = 1.0 / period
    above = ptp > level
    if not np.any(above):
        return EnvelopeFit(Trend.AT_REST, frequency_hz=frequency)
    times, ptp = times[above], ptp[above]
    # The span judged ends at the last point above the floor (a signal that came to rest is
    # judged on the last part of its motion).
    selected = times >= times[-1] - fit_fraction * (times[-1] - t[0])
    if np.count_nonzero(selected) < min_points:
        selected = np.arange(times.size) >= times.size - min_points
    if times.size < min_points:
        return EnvelopeFit(Trend.NOT_RESOLVED, frequency_hz=frequency, points=int(times.size))
    return _log_linear_fit(times[selected], ptp[selected], growth_tolerance, confidence,
                           NEIGHBOUR_INFLATION, frequency)


@functools.lru_cache(maxsize=1024)
def _t_quantile(probability, dof):
    """Student's t quantile (``scipy.stats.t.ppf``, a pure function kept per process)."""
    return float(stats.t.ppf(probability, dof))


def _log_linear_fit(x, amplitude, growth_tolerance, confidence, inflation, frequency):
    """Least-squares line through ``(x, ln amplitude)`` and the trend it shows."""
    log_amplitude = np.log(amplitude)
    n = x.size
    centred = x - x.mean()
    sxx = float(centred @ centred)
    rate = float(centred @ log_amplitude) / sxx
    intercept = float(log_amplitude.mean())
    residual = log_amplitude - intercept - rate * centred
    scatter = math.sqrt(float(residual @ residual) / (n - 2))
    error = scatter / math.sqrt(sxx) * inflation
    half = _t_quantile(0.5 + confidence / 2.0, n - 2) * error
    low, high = rate - half, rate + half
    if low > 0.0 and rate > growth_tolerance:
        trend = Trend.GROWING
    elif high < 0.0 and rate < -growth_tolerance:
        trend = Trend.DECAYING
    else:
        trend = Trend.STEADY
    return EnvelopeFit(trend, rate, (low, high), frequency, int(n),
                       (float(x[0]), float(x[-1])),
                       math.exp(intercept + rate * centred[0]),
                       math.exp(intercept + rate * centred[-1]), scatter)


def _monotone_fit(t, y, growth_tolerance, confidence, min_points):
    """The trend of a signal without a resolved oscillation: of |y'| when y is monotone.

    For y = y_inf + A e^(g t), ln |y'| = ln |A g| + g t, whatever y_inf: the same growth
    rate as an envelope. The span ``t`` is tried whole, then its last half (an oscillation
    that died out into a slower settling); on each, y' must keep its sign and ln |y'| must
    lie within :data:`MONOTONE_SCATTER` of its line (a part of a slow oscillation does
    not), else :attr:`Trend.NOT_RESOLVED`. The points are ``4 min_points`` samples of |y'|
    evenly spread over the span (``frequency_hz`` None).
    """
    for first in (0, t.size // 2):
        times, values = t[first:], y[first:]
        if times.size < 4 * min_points:
            break
        slope = np.diff(values) / np.diff(times)
        if np.any(slope[:-1] * slope[1:] < 0.0) or not np.all(slope != 0.0):
            continue
        picks = np.linspace(0, slope.size - 1, 4 * min_points).round().astype(int)
        middle = 0.5 * (times[:-1] + times[1:])
        fit = _log_linear_fit(middle[picks], np.abs(slope[picks]), growth_tolerance,
                              confidence, 1.0, None)
        if fit.scatter <= MONOTONE_SCATTER:
            return fit
    return EnvelopeFit(Trend.NOT_RESOLVED)


# --- the run's extent, its final window and its phases ----------------------------------------

def run_extent(run: 'RunData') -> tuple[float, float]:
    """``(start_s, end_s)`` of the run: its data, and before or after it the missing steps.

    A bag that lost its first or last steps (``run.metadata['gaps']``, from
    :func:`.bag_data.run_from_bag`) starts or ends where the gap does, not at its first or
    last sample.
    """
    start, end = float(run.t[0]), float(run.t[-1])
    for gap_start, gap_end in run.metadata.get('gaps', []) or []:
        if gap_start <= start:
            start = min(start, float(gap_start))
        if gap_end >= end:
            end = max(end, float(gap_end))
    return start, end


@dataclass(frozen=True)
class FinalWindow:
    """The final window of a run: the last :data:`FINAL_FRACTION` of its duration.

    Attributes
    ----------
    start_s, end_s : float
        The window in the run's time [s].
    indices : slice
        The samples of it that the verdicts use: those after the last data gap inside it.
    complete : bool
        False when a gap cuts the window (its samples then begin after the gap) or the run's
        last steps are missing.
    """

    start_s: float
    end_s: float
    indices: slice
    complete: bool

    def span(self, t: np.ndarray) -> Optional[list[float]]:
        """``[first, last]`` sample time used [s], None when the window holds no sample."""
        if self.indices.stop - self.indices.start < 1:
            return None
        return [float(t[self.indices.start]), float(t[self.indices.stop - 1])]


def final_window(run: 'RunData', fraction: float = FINAL_FRACTION) -> FinalWindow:
    """The final window of ``run`` (:class:`FinalWindow`).

    Parameters
    ----------
    run : RunData
    fraction : float
        Fraction of the run's duration (:func:`run_extent`), in (0, 1].
    """
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f'final fraction must be in (0, 1], found {fraction!r}')
    start, end = run_extent(run)
    t = run.t
    window_start = end - fraction * (end - start)
    # Whole steps: a window of 10 % of 5 s at 1 ms holds the 501 samples from 4.5 s.
    step = float(np.median(np.diff(t)))
    first = int(np.searchsorted(t, window_start - 1e-6 * step, side='left'))
    complete = True
    for gap_start, gap_end in run.metadata.get('gaps', []) or []:
        if gap_end > window_start and gap_start < end:
            complete = False
            if gap_end <= t[-1]:
                first = max(first, int(np.searchsorted(t, gap_end, side='left')))
    first = min(first, t.size - 1)
    return FinalWindow(float(window_start), float(end), slice(first, t.size), complete)


def phase_bounds(run: 'RunData') -> int:
    """Index of the first sample of the contact phase: the first f > 0 or the accepted
    switch, whichever comes first; ``run.t.size`` when there is neither."""
    boundary = run.t.size
    contact = np.flatnonzero(run.force > 0.0)
    if contact.size:
        boundary = int(contact[0])
    for event in run.events:
        what = str(event.get('what', ''))
        accepted = event.get('accepted', True)
        accepted = accepted.strip().lower() in ('true', '1', 'yes') \
            if isinstance(accepted, str) else bool(accepted)
        if what.startswith('contact') and accepted and event.get('time_s') is not None:
            index = int(np.searchsorted(run.t, float(event['time_s']) - 1e-12))
            boundary = min(boundary, index)
    return boundary


def _rows_finite(array):
    """``np.all(np.isfinite(array), axis=1)`` of a 2-D array, column by column (the same
    booleans; NumPy's reduction over a short last axis is slow)."""
    finite = np.ones(array.shape[0], dtype=bool)
    for column in range(array.shape[1]):
        finite &= np.isfinite(array[:, column])
    return finite


def plant_stop(run: 'RunData') -> Optional[str]:
    """Why the plant stopped (it diverged), or None.

    The plant stops when its state leaves ``state.max_abs`` or becomes non-finite: the
    engines end with ``metadata['end_reason']`` 'plant stopped: ...', the node reports a
    ``plant_faults`` status ``diverged`` (in a bag's ``metadata['faults']``). A recorded
    state sample that is not finite counts too.
    """
    for fault in run.metadata.get('faults', []) or []:
        if isinstance(fault, dict) and fault.get('name') == PlantEvent.DIVERGED.value:
            return str(fault.get('message', 'plant stopped'))
    reason = run.metadata.get('end_reason')
    if isinstance(reason, str) and reason.startswith('plant stopped'):
        return reason
    finite = np.isfinite(run.theta)
    for column in (run.theta_dot, run.x, run.x_dot, run.force):
        finite &= np.isfinite(column)
    for modes in (run.q, run.q_dot):
        finite &= _rows_finite(modes)
    bad = np.flatnonzero(~finite)
    if bad.size:
        return f'state not finite from t = {run.t[bad[0]]:.6g} s'
    return None


def _last_stretch(run, start, stop):
    """Indices [a, stop) of the gap-free stretch at the end of samples [start, stop)."""
    t = run.t
    if stop - start < 2:
        return start, stop
    spacing = np.diff(t[start:stop])
    step = float(np.median(spacing))
    jumps = np.flatnonzero(spacing > 1.5 * step)
    if jumps.size:
        start = start + int(jumps[-1]) + 1
    return start, stop


def _phase_signals(run, phase, start, stop, x_wall):
    """The signals judged in a phase: each mode q_i and the tip (x - x_wall in contact,
    x - x_d in free motion)."""
    signals = {f'q_{i + 1}': run.q[start:stop, i] for i in range(run.n_modes)}
    if phase == 'contact' and math.isfinite(x_wall):
        signals['tip'] = run.x[start:stop] - x_wall
    else:
        x_d = run.x_d
        known = np.flatnonzero(np.isfinite(x_d))
        if known.size >= 2:
            desired = np.interp(run.t[start:stop], run.t[known], x_d[known])
            signals['tip'] = run.x[start:stop] - desired
    return signals


@dataclass(frozen=True)
class PhaseAssessment:
    """The verdict on one phase of a run (:func:`assess_phase`).

    Attributes
    ----------
    phase : str
        ``'free'`` or ``'contact'``.
    span_s : (float, float)
        First and last sample of the phase [s].
    verdict : Stability
    reason : str
    fits : dict
        Signal name (``q_1``, ..., ``tip``) -> :class:`EnvelopeFit` over the phase's last
        gap-free stretch.
    final_separations : int or None
        Contact losses in the final window (contact phase only).
    """

    phase: str
    span_s: tuple
    verdict: Stability
    reason: str
    fits: dict
    final_separations: Optional[int] = None

    def tip_decay(self) -> tuple:
        """``(decay rate [1/s] or None, why None)`` of the tip's envelope (what the force
        and the penetration follow), for the duration a run needs to settle."""
        tip = self.fits.get('tip')
        if tip is None or tip.trend is Trend.NOT_RESOLVED:
            return None, ('the tip envelope is not resolved in this run: a longer --duration '
                          'may settle it')
        if tip.trend is Trend.DECAYING:
            return tip.decay_rate_per_s, ''
        if tip.trend is Trend.AT_REST:
            return None, 'the tip is at rest'
        return None, f'the tip envelope does not decay ({tip.trend.value}): a longer run ' \
            'will not settle'

    def as_dict(self) -> dict:
        """JSON-ready (``summary.json``)."""
        document: dict[str, Any] = {'span_s': [float(v) for v in self.span_s],
                                    'verdict': self.verdict.value, 'reason': self.reason,
                                    'envelopes': {name: fit.as_dict()
                                                  for name, fit in self.fits.items()}}
        if self.final_separations is not None:
            document['final_separations'] = self.final_separations
        return document


def assess_phase(run: 'RunData', phase: str, start: int, stop: int, final: FinalWindow,
                 stopped: Optional[str], x_wall: float = math.nan,
                 limit_separations: int = LIMIT_CYCLE_SEPARATIONS,
                 **fit_options: Any) -> PhaseAssessment:
    """The verdict on one phase of a run: diverged, growing, limit cycle or stable.

    Parameters
    ----------
    run : RunData
    phase : str
        ``'free'`` or ``'contact'``.
    start, stop : int
        Its samples [start, stop), at least 2.
    final : FinalWindow
        The run's final window (for the limit cycle).
    stopped : str or None
        :func:`plant_stop` of the run; it applies to the phase the run ended in.
    x_wall : float
        Wall position [m] (the contact tip signal is x - x_wall).
    limit_separations : int
        :data:`LIMIT_CYCLE_SEPARATIONS`.
    **fit_options
        Passed to :func:`envelope_fit`.

    Returns
    -------
    PhaseAssessment
    """
    if phase not in ('free', 'contact'):
        raise ValueError(f"phase must be 'free' or 'contact', found {phase!r}")
    t = run.t
    ends_run = stop == t.size
    a, b = _last_stretch(run, start, stop)
    # The envelopes up to the first sample that is not finite (a diverged state).
    bad = np.flatnonzero(~(_rows_finite(run.q[a:b]) & np.isfinite(run.x[a:b])))
    b = a + int(bad[0]) if bad.size else b
    fits = {}
    span = t[a:b]
    shared = _SharedTimes(span) if span.size >= 16 else None  # the signals' common times
    for name, signal in _phase_signals(run, phase, a, b, x_wall).items():
        fits[name] = _envelope_fit(span, signal, shared, **fit_options) if b - a >= 2 \
            else EnvelopeFit(Trend.NOT_RESOLVED)
    growing = [name for name, fit in fits.items() if fit.trend is Trend.GROWING]
    separations = None
    if phase == 'contact':
        window = slice(max(final.indices.start, start), stop)
        contact = run.force[window] > 0.0
        separations = int(np.count_nonzero(contact[:-1] & ~contact[1:]))
    if stopped is not None and ends_run:
        verdict = Stability.DIVERGED
        reason = stopped if stopped.startswith('plant stopped') else f'plant stopped: {stopped}'
    elif growing:
        verdict = Stability.GROWING
        reason = 'envelope grows beyond its noise: ' + '; '.join(
            f'{name} {fits[name].text()}' for name in growing)
    elif separations is not None and ends_run and separations >= limit_separations:
        verdict = Stability.LIMIT_CYCLE
        times = 'once' if separations == 1 else f'{separations} times'
        reason = (f'bounded, but contact is lost {times} in the final '
                  f'{final.end_s - final.start_s:.3g} s (chattering, not stable contact)')
        tip = fits.get('tip')
        if tip is not None and tip.trend is Trend.DECAYING:
            reason += (f'; the tip envelope still {tip.text()}: a longer run tells whether '
                       'the bouncing stops')
    else:
        judged = ', '.join(f'{name} {fit.trend.value}' for name, fit in fits.items())
        tip = fits.get('tip')
        if tip is None or tip.trend is Trend.NOT_RESOLVED:
            verdict = Stability.NOT_RESOLVED
            reason = (f'not judged: the tip envelope is not resolved in {t[b - 1] - t[a]:.3g} '
                      f's (fewer than {MIN_PERIODS:g} periods of its oscillation, or an '
                      'oscillation and a slower settling mixed over the judged half); nothing '
                      f'grows that is resolved ({judged})')
        else:
            verdict = Stability.STABLE
            reason = f'no envelope grows beyond its noise ({judged})'
        if separations is not None and ends_run:
            reason += '; no separation in the final window'
    return PhaseAssessment(phase, (float(t[start]), float(t[stop - 1])), verdict, reason,
                           fits, separations)


# --- settled --------------------------------------------------------------------------------

def predicted_equilibrium(stiffness: float, wall_stiffness: float, depth: float) -> tuple:
    """The contact equilibrium of eqs. 69-71: ``(penetration [m], force [N])``.

    penetration = K d / (K + k_e), force = K k_e d / (K + k_e) (``docs/controller.md``,
    section 9); NaN when a value is unknown.
    """
    if not all(math.isfinite(v) for v in (stiffness, wall_stiffness, depth)) or \
            stiffness + wall_stiffness == 0.0:
        return math.nan, math.nan
    penetration = stiffness * depth / (stiffness + wall_stiffness)
    return penetration, stiffness * wall_stiffness * depth / (stiffness + wall_stiffness)


def _percent(fraction):
    """``fraction`` in percent, 3 significant digits (``'97.4 %'``, ``'0.00089 %'``)."""
    return f'{100.0 * fraction:.3g} %'


def _round_up_duration(seconds):
    """A duration to suggest: ``seconds`` rounded up to 1 s below 10 s, else to 5 s."""
    step = 1.0 if seconds < 10.0 else 5.0
    return step * math.ceil(seconds / step - 1e-9)


def settle_check(run: 'RunData', final: FinalWindow, penetration_predicted: float,
                 force_predicted: float, x_wall: float, decay_rate_per_s: Optional[float],
                 no_decay: str = '', tolerance: float = SETTLE_TOLERANCE) -> dict[str, Any]:
    """Whether the run settled at the predicted contact equilibrium, and if not by how much.

    Settled: in contact at every sample of the final window, and |f - f*| and |p - p*| within
    ``tolerance`` of f* and p* (eqs. 69-71) at every one of them.

    Parameters
    ----------
    run : RunData
    final : FinalWindow
    penetration_predicted, force_predicted : float
        p* [m], f* [N] (:func:`predicted_equilibrium`).
    x_wall : float
        Wall position [m].
    decay_rate_per_s : float or None
        Decay rate of the contact phase's slowest envelope [1/s], for the suggested duration
        (:meth:`PhaseAssessment.tip_decay`).
    no_decay : str
        Why there is no decay rate (said when the run is not settled).
    tolerance : float
        :data:`SETTLE_TOLERANCE`.

    Returns
    -------
    dict
        ``settled``, ``steady`` (in contact, force and penetration spread within
        ``2 tolerance`` of the prediction: at rest, wherever), ``window_s``, ``in_contact``
        (every sample), ``force_spread_n`` and
        ``penetration_spread_m`` (peak to peak over the window), ``force_deviation`` and
        ``penetration_deviation`` (largest |value - predicted| / predicted), ``tolerance``,
        ``reason`` and ``suggested_duration_s`` (None when a longer run would not help or
        is not needed).
    """
    if not tolerance > 0.0:
        raise ValueError(f'settle tolerance must be > 0, found {tolerance!r}')
    window = final.indices
    force = run.force[window]
    penetration = run.x[window] - x_wall
    result: dict[str, Any] = {'settled': False, 'steady': False,
                              'window_s': final.span(run.t), 'in_contact': False,
                              'force_spread_n': None, 'penetration_spread_m': None,
                              'force_deviation': None, 'penetration_deviation': None,
                              'tolerance': tolerance, 'reason': '',
                              'suggested_duration_s': None}
    if force.size == 0:
        result['reason'] = 'the final window holds no data'
        return result
    if not (math.isfinite(force_predicted) and force_predicted > 0.0
            and math.isfinite(penetration_predicted) and penetration_predicted > 0.0):
        result['reason'] = 'no contact equilibrium predicted (no contact phase or its set-up ' \
            'is unknown)'
        return result
    finite = bool(np.all(np.isfinite(force)) and np.all(np.isfinite(penetration)))
    result['in_contact'] = in_contact = finite and bool(np.all(force > 0.0))
    if finite:
        result.update(
            force_spread_n=float(np.ptp(force)), penetration_spread_m=float(np.ptp(penetration)),
            force_deviation=float(np.max(np.abs(force - force_predicted)) / force_predicted),
            penetration_deviation=float(np.max(np.abs(penetration - penetration_predicted))
                                        / penetration_predicted))
    deviation = max(result['force_deviation'], result['penetration_deviation']) if finite \
        else math.inf
    settled = finite and in_contact and deviation <= tolerance
    result['settled'] = bool(settled)
    # Steady: in contact within a band as wide as the settled one (2 tolerance), wherever.
    spread = max(result['force_spread_n'] / force_predicted,
                 result['penetration_spread_m'] / penetration_predicted) if finite else math.inf
    result['steady'] = bool(finite and in_contact and spread <= 2.0 * tolerance)
    span = final.end_s - final.start_s
    if settled:
        result['reason'] = (f'in contact over the final {span:.3g} s, force and penetration '
                            f'within {_percent(deviation)} of eqs. 69-71 (tolerance '
                            f'{_percent(tolerance)})')
        return result
    if not finite:
        result['reason'] = 'state not finite in the final window'
        return result
    lost = int(np.count_nonzero(force <= 0.0))
    head = (f'not in contact at {lost} of {force.size} samples of the final {span:.3g} s'
            if not in_contact else f'in contact over the final {span:.3g} s')
    reason = (f'{head}; force and penetration deviate up to {_percent(deviation)} from eqs. '
              f'69-71 (tolerance {_percent(tolerance)}), spread {_percent(spread)} of it')
    if result['steady']:
        reason += ': steady, but not at the predicted equilibrium'
    elif decay_rate_per_s is not None and decay_rate_per_s > 0.0:
        more = math.log(deviation / tolerance) / decay_rate_per_s
        suggestion = _round_up_duration(final.end_s + more)
        result['suggested_duration_s'] = suggestion
        reason += (f'; the tip envelope decays at {decay_rate_per_s:.3g} 1/s: about '
                   f'{more:.3g} s more if it keeps decaying, try --duration {suggestion:g}')
    else:
        reason += '; ' + (no_decay or 'no decay rate: a longer run may not settle')
    result['reason'] = reason
    return result
