"""The definitions of flexlink_impedance_controller.analysis.verdicts on signals with known
answers.

Each synthetic signal has a known envelope (growth, decay, two modes beating, a limit cycle,
noise); the estimator must classify it and give its rate. A second estimator,
``envelope_reference.damped_sine_rate`` (a non-linear least-squares fit of a damped sinusoid,
nothing shared with the module's extrema), checks the rates where the signal is one.
"""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.signal import find_peaks

from support.envelope_reference import damped_sine_rate
from flexlink_impedance_controller.runs.data import RunData
from flexlink_impedance_controller.analysis import verdicts
from flexlink_impedance_controller.analysis.verdicts import (
    assess_phase, CONFIDENCE, envelope_fit, final_window, FinalWindow, plant_stop,
    predicted_equilibrium, run_extent, run_stability, settle_check, Stability, Trend)

STEP = 0.001


def times(duration, start=0.0):
    return start + np.arange(int(round(duration / STEP)) + 1) * STEP


@pytest.mark.parametrize('rate', [-0.8, -0.3, 0.25, 0.6])
def test_known_growth_and_decay_with_a_drifting_mean(rate):
    t = times(12.0)
    y = 0.02 + 0.003 * t - 0.0004 * t ** 2 + 0.01 * np.exp(rate * t) * np.sin(2 * np.pi * 1.7 * t
                                                                              + 0.4)
    fit = envelope_fit(t, y)
    assert fit.trend is (Trend.GROWING if rate > 0 else Trend.DECAYING)
    assert fit.growth_rate_per_s == pytest.approx(rate, abs=2e-3)
    assert fit.decay_rate_per_s == -fit.growth_rate_per_s  # the sign is in the name
    low, high = fit.decay_rate_ci_per_s
    assert low <= fit.decay_rate_per_s <= high
    assert fit.frequency_hz == pytest.approx(1.7, rel=0.02)
    # The fit is over the second half of the span.
    assert fit.fit_span_s[0] >= 6.0 - 1.0 / 1.7 and fit.fit_span_s[1] <= 12.0
    late = t >= 6.0
    assert damped_sine_rate(t[late], y[late], 1.7) == pytest.approx(fit.growth_rate_per_s,
                                                                    abs=5e-3)


def test_two_modes_beating_is_no_trend_and_two_decays_give_the_slower():
    t = times(30.0)
    beating = np.sin(2 * np.pi * 2.0 * t) + 0.5 * np.sin(2 * np.pi * 2.3 * t + 1.0)
    fit = envelope_fit(t, beating)
    assert fit.trend is Trend.STEADY
    low, high = fit.growth_rate_ci_per_s
    assert low < 0.0 < high
    assert fit.scatter > 0.1  # the beat is the noise of this envelope, not a trend
    # Two decaying modes: the second half shows the slower one.
    two = np.exp(-0.2 * t) * np.sin(2 * np.pi * 1.1 * t) \
        + 3.0 * np.exp(-1.5 * t) * np.sin(2 * np.pi * 3.7 * t)
    fit = envelope_fit(t, two)
    assert fit.trend is Trend.DECAYING
    assert fit.decay_rate_per_s == pytest.approx(0.2, rel=0.02)


def test_limit_cycle_of_a_van_der_pol_oscillator_is_bounded():
    # x'' - mu (1 - x^2) x' + w^2 x = 0, w = 2 pi rad/s, mu = 0.5: the amplitude grows from
    # 0.1 (at about mu / 2 = 0.25 1/s) to the limit cycle (about 2) and stays there.
    def van_der_pol(_, state, mu=0.5, omega=2 * np.pi):
        x, v = state
        return [v, mu * (1 - x ** 2) * v - omega ** 2 * x]
    t = times(60.0)
    solution = solve_ivp(van_der_pol, (0.0, 60.0), [0.1, 0.0], t_eval=t, rtol=1e-10,
                         atol=1e-12)
    x = solution.y[0]
    early = envelope_fit(t[t <= 8.0], x[t <= 8.0])
    assert early.trend is Trend.GROWING  # the approach to the cycle grows
    late = envelope_fit(t[t >= 30.0], x[t >= 30.0])
    assert late.trend is Trend.STEADY
    assert abs(late.growth_rate_per_s) < 1e-3
    assert late.ptp_end == pytest.approx(np.ptp(x[t >= 50.0]), rel=0.01)  # about 4


@pytest.mark.parametrize('seed', range(3))
def test_noise(seed):
    rng = np.random.default_rng(seed)
    t = times(15.0)
    phase = rng.uniform(0, 2 * np.pi)
    steady = np.sin(2 * np.pi * 2.0 * t + phase) + 0.05 * rng.standard_normal(t.size)
    assert envelope_fit(t, steady).trend is Trend.STEADY
    decaying = np.exp(-0.3 * t) * np.sin(2 * np.pi * 2.0 * t + phase) \
        + 0.002 * rng.standard_normal(t.size)
    fit = envelope_fit(t, decaying)
    assert fit.trend is Trend.DECAYING
    assert fit.decay_rate_per_s == pytest.approx(0.3, rel=0.03)
    late = t >= 7.5
    assert damped_sine_rate(t[late], decaying[late], 2.0) == pytest.approx(-0.3, rel=0.05)
    # Noise alone never reads as growth.
    assert envelope_fit(t, 1e-3 * rng.standard_normal(t.size)).trend is not Trend.GROWING


def test_false_growth_rate_of_a_steady_noisy_oscillation():
    # The interval's level: a steady oscillation with noise is called growing or decaying in
    # few of 40 draws (the interval is two-sided at CONFIDENCE).
    rng = np.random.default_rng(7)
    t = times(10.0)
    called = 0
    for _ in range(40):
        y = np.sin(2 * np.pi * 2.0 * t + rng.uniform(0, 6)) + 0.01 * rng.standard_normal(t.size)
        called += envelope_fit(t, y, growth_tolerance=0.0).trend is not Trend.STEADY
    assert called <= 40 * (1 - CONFIDENCE) * 3


def test_rest_monotone_and_too_short():
    t = times(10.0)
    assert envelope_fit(t, np.full(t.size, 0.3)).trend is Trend.AT_REST
    assert envelope_fit(t, np.zeros(t.size)).trend is Trend.AT_REST
    # A peak-to-peak just above the floor (1e-10 of max |y|), every sample within the floor
    # of the last one: at rest (it raised IndexError).
    blip = np.ones(t.size)
    blip[0], blip[1] = 1.0 + 0.9e-10, 1.0 - 0.9e-10
    assert envelope_fit(t, blip).trend is Trend.AT_REST
    # Decayed to rest in the first half: judged on the last half of its motion.
    fit = envelope_fit(t, np.exp(-4.0 * t) * np.sin(2 * np.pi * 3 * t))
    assert fit.trend is Trend.DECAYING and fit.decay_rate_per_s == pytest.approx(4.0, rel=1e-3)
    assert fit.fit_span_s[1] < 6.0  # 2 e^(-4 t) is below 1e-10 after 5.9 s
    # Settled without an oscillation: judged (by |y'|) on its motion before it came to rest.
    fit = envelope_fit(t, 1.0 - np.exp(-30.0 * t))
    assert fit.trend is Trend.DECAYING and fit.decay_rate_per_s == pytest.approx(30.0, rel=1e-4)
    assert fit.fit_span_s[1] < 0.8  # 1 - y is below 1e-10 from 0.77 s
    # No oscillation: the trend of |y'|, the same rate for y_inf + A e^(g t).
    settling = 0.5 - 0.2 * np.exp(-0.4 * t)
    fit = envelope_fit(t, settling)
    assert fit.trend is Trend.DECAYING and fit.frequency_hz is None
    assert fit.decay_rate_per_s == pytest.approx(0.4, rel=1e-3)
    fit = envelope_fit(t, 0.1 + 1e-3 * np.exp(0.3 * t))
    assert fit.trend is Trend.GROWING and fit.growth_rate_per_s == pytest.approx(0.3, rel=1e-3)
    # 1.5 periods: not resolved, neither growing nor decaying.
    short = times(1.5)
    assert envelope_fit(short, np.sin(2 * np.pi * short)).trend is Trend.NOT_RESOLVED
    assert envelope_fit(short[:10], short[:10]).trend is Trend.NOT_RESOLVED
    with pytest.raises(ValueError, match='one length'):
        envelope_fit(t, t[:-1])
    with pytest.raises(ValueError, match='confidence'):
        envelope_fit(t, t, confidence=1.0)


def test_growth_tolerance_is_a_parameter():
    t = times(20.0)
    y = np.exp(0.005 * t) * np.sin(2 * np.pi * 2.0 * t)
    assert envelope_fit(t, y).trend is Trend.STEADY  # below the default 0.01 1/s
    assert envelope_fit(t, y, growth_tolerance=0.001).trend is Trend.GROWING


# --- verdicts on runs --------------------------------------------------------------------------

def contact_run(duration=10.0, bounce_until=None, growth=-0.5, gaps=(), metadata=None):
    """A run in contact from 1 s: the tip oscillates about 2 mm of penetration with the given
    envelope growth; with ``bounce_until`` the oscillation is large enough to leave the wall
    until then (and to the end when it is None and growth >= 0)."""
    t = times(duration)
    after = np.clip(t - 1.0, 0.0, None)
    amplitude = 0.001 * np.exp(growth * after)
    if bounce_until is not None:
        amplitude = np.where(t < bounce_until, 0.004, 0.001 * np.exp(growth * after))
    penetration = np.where(t < 1.0, -0.05 * (1.0 - t),
                           0.002 + amplitude * np.sin(2 * np.pi * 4.0 * after))
    x = 0.16 + penetration
    force = np.clip(100.0 * penetration, 0.0, None)
    q = np.column_stack([amplitude * np.cos(2 * np.pi * 4.0 * after) * (t >= 1.0)])
    return RunData(t=t, theta=x, theta_dot=np.gradient(x, t), q=q, q_dot=np.gradient(q[:, 0], t),
                   x=x, x_dot=np.gradient(x, t), force=force, x_d=np.full(t.size, 0.18),
                   metadata=dict(metadata or {}, gaps=list(gaps)))


def judge(run, x_wall=0.16):
    final = final_window(run)
    stopped = plant_stop(run)
    boundary = int(np.argmax(run.force > 0))
    phases = [assess_phase(run, 'free', 0, boundary, final, stopped, x_wall),
              assess_phase(run, 'contact', boundary, run.t.size, final, stopped, x_wall)]
    return phases, final


def test_phase_verdicts_stable_growing_limit_cycle_diverged():
    (free, contact), _ = judge(contact_run())
    assert contact.verdict is Stability.STABLE
    assert contact.fits['tip'].trend is Trend.DECAYING
    assert contact.fits['tip'].decay_rate_per_s == pytest.approx(0.5, rel=0.01)
    assert contact.final_separations == 0
    assert run_stability([free.verdict, contact.verdict]) is Stability.STABLE

    (_, contact), _ = judge(contact_run(growth=0.3))
    assert contact.verdict is Stability.GROWING
    assert 'tip growing' in contact.reason and 'q_1 growing' in contact.reason

    # Bouncing (penetration down to -2 mm) with a steady envelope to the end: a limit cycle.
    run = contact_run(bounce_until=20.0)
    (_, contact), final = judge(run)
    window = run.force[final.indices] > 0
    assert contact.final_separations == np.count_nonzero(window[:-1] & ~window[1:]) == 4
    assert contact.verdict is Stability.LIMIT_CYCLE
    assert 'lost 4 times in the final 1 s' in contact.reason
    # The same bouncing that stops at 5 s: stable at the end.
    (_, contact), _ = judge(contact_run(bounce_until=5.0))
    assert contact.verdict is Stability.STABLE and contact.final_separations == 0

    run = contact_run(metadata={'end_reason': 'plant stopped: state left the bound 1000'})
    assert plant_stop(run) == 'plant stopped: state left the bound 1000'
    (_, contact), _ = judge(run)
    assert contact.verdict is Stability.DIVERGED
    assert contact.reason == 'plant stopped: state left the bound 1000'
    bag = contact_run(metadata={'faults': [{'name': 'diverged', 'message': 'plant stopped: x'}]})
    assert plant_stop(bag) == 'plant stopped: x'
    broken = contact_run()
    broken.x[-3:] = np.nan
    assert plant_stop(broken) == 'state not finite from t = 9.998 s'
    assert plant_stop(contact_run()) is None
    assert run_stability([Stability.GROWING, Stability.STABLE]) is Stability.GROWING
    assert run_stability([Stability.STABLE, Stability.NOT_RESOLVED]) is Stability.NOT_RESOLVED


def test_a_contact_phase_too_short_to_judge_is_not_resolved():
    (_, contact), _ = judge(contact_run(duration=1.5))
    assert contact.verdict is Stability.NOT_RESOLVED
    assert 'not judged' in contact.reason


def test_final_window_and_run_extent_with_gaps():
    run = contact_run()
    final = final_window(run)
    assert (final.start_s, final.end_s, final.complete) == (pytest.approx(9.0), 10.0, True)
    assert final.indices == slice(9000, 10001)  # 10 % of 10 s: 1001 samples from 9 s
    # A gap inside the window: the verdicts use the samples after it.
    keep = (run.t < 9.3) | (run.t > 9.5)
    holed = RunData(t=run.t[keep], theta=run.theta[keep], theta_dot=run.theta_dot[keep],
                    q=run.q[keep], q_dot=run.q_dot[keep], x=run.x[keep], x_dot=run.x_dot[keep],
                    force=run.force[keep], metadata={'gaps': [(9.3, 9.501)]})
    final = final_window(holed)
    assert not final.complete
    assert final.span(holed.t) == [pytest.approx(9.501), 10.0]
    # The first second lost (a repaired bag): the run still started at 0 and lasted 10 s.
    late = run.t >= 1.0
    cut = RunData(t=run.t[late], theta=run.theta[late], theta_dot=run.theta_dot[late],
                  q=run.q[late], q_dot=run.q_dot[late], x=run.x[late], x_dot=run.x_dot[late],
                  force=run.force[late], metadata={'gaps': [(0.0, 1.0)]})
    assert run_extent(cut) == (0.0, 10.0)
    assert final_window(cut).start_s == pytest.approx(9.0)
    # The last second lost: the window is the last 10 % of the run, its data end at 9 s.
    early = run.t <= 9.0
    tail = RunData(t=run.t[early], theta=run.theta[early], theta_dot=run.theta_dot[early],
                   q=run.q[early], q_dot=run.q_dot[early], x=run.x[early],
                   x_dot=run.x_dot[early], force=run.force[early],
                   metadata={'gaps': [(9.0, 10.0)]})
    assert run_extent(tail) == (0.0, 10.0)
    final = final_window(tail)
    assert not final.complete and final.span(tail.t) == [9.0, 9.0]


def test_settled_and_by_how_much():
    penetration, force = predicted_equilibrium(12.5, 100.0, 0.02)
    assert (penetration, force) == (pytest.approx(12.5 * 0.02 / 112.5),
                                    pytest.approx(12.5 * 100 * 0.02 / 112.5))
    assert all(math.isnan(v) for v in predicted_equilibrium(math.nan, 100.0, 0.02))
    t = times(10.0)
    # Force and penetration decaying at 0.5 1/s onto the prediction.
    deviation = 5.0 * np.exp(-0.5 * t) * np.sin(2 * np.pi * 3 * t)
    x = 0.16 + penetration * (1 + deviation)
    run = RunData(t=t, theta=x, theta_dot=x, q=np.zeros((t.size, 1)),
                  q_dot=np.zeros((t.size, 1)), x=x, x_dot=x, force=100.0 * (x - 0.16))
    final = final_window(run)
    result = settle_check(run, final, penetration, 100.0 * penetration, 0.16, 0.5)
    expected = float(np.max(np.abs(deviation[9000:])))
    assert result['settled'] is False
    assert result['force_deviation'] == pytest.approx(expected, rel=1e-9)
    assert result['penetration_deviation'] == pytest.approx(expected, rel=1e-9)
    assert result['in_contact']
    # About ln(deviation / 2 %) / 0.5 s more: the suggestion is the end plus that, rounded up.
    more = math.log(expected / 0.02) / 0.5
    assert result['suggested_duration_s'] == 5.0 * math.ceil((10.0 + more) / 5.0)
    assert f'try --duration {result["suggested_duration_s"]:g}' in result['reason']
    assert settle_check(run, final, penetration, 100.0 * penetration, 0.16, 0.5,
                        tolerance=0.1)['settled'] is True
    # Steady, 10 % short of the prediction: no suggestion.
    x = np.full(t.size, 0.16 + 0.9 * penetration)
    still = RunData(t=t, theta=x, theta_dot=x, q=np.zeros((t.size, 1)),
                    q_dot=np.zeros((t.size, 1)), x=x, x_dot=x, force=100.0 * (x - 0.16))
    steady = settle_check(still, final, penetration, 100.0 * penetration, 0.16, 0.5)
    assert steady['force_deviation'] == pytest.approx(0.1)
    assert not steady['settled'] and steady['suggested_duration_s'] is None
    assert 'steady, but not at the predicted equilibrium' in steady['reason']
    # No decay rate: said why.
    none = settle_check(run, final, penetration, 100.0 * penetration, 0.16, None,
                        'the tip envelope does not decay')
    assert none['suggested_duration_s'] is None and 'does not decay' in none['reason']
    empty = FinalWindow(9.0, 10.0, slice(10001, 10001), False)
    assert settle_check(run, empty, penetration, 1.0, 0.16, None)['reason'] == \
        'the final window holds no data'


# --- the faster helpers are the NumPy/SciPy operations they replace, bit for bit -------------
#
# Each faster spelling (a kept window or set of frequencies, np.polyfit's operations computed
# once per span, the spectrum's magnitude over the bins read, the alternating extrema without
# a walk, one max and one min for max |y| and the peak to peak, the finite mask without
# stacking the state, the times shared by the signals of a phase) against the plain
# NumPy/SciPy calls it stands for, on random signals of 16 to 20000 samples with trends,
# oscillations and noise; equality is of the bits (-0.0 and 0.0 differ).

def same_bits(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def random_span(rng, low=16, high=20000):
    """A uniform time grid of 16 to 20000 samples (log-uniform), random start and step."""
    n = int(np.exp(rng.uniform(np.log(low), np.log(high))))
    step = float(rng.choice([1e-3, 5e-4, 2e-3, rng.uniform(1e-4, 1e-2)]))
    return float(rng.uniform(-5.0, 20.0)) + step * np.arange(n)


def random_signal(rng, t):
    """Oscillations with exponential envelopes on a trend and an offset, with noise."""
    span = t[-1] - t[0]
    step = span / (t.size - 1)
    y = np.zeros(t.size)
    for _ in range(int(rng.integers(1, 3))):
        frequency = np.exp(rng.uniform(np.log(0.5 / span), np.log(0.45 / step)))
        growth = rng.normal(0.0, 2.0 / span)
        y += rng.normal() * np.exp(growth * (t - t[0])) * np.sin(
            2 * np.pi * frequency * t + rng.uniform(0, 2 * np.pi))
    y += rng.normal() * (t - t[0]) * rng.integers(0, 2) + rng.normal() * rng.integers(0, 2)
    return y + float(rng.choice([0.0, 1e-3, 0.1])) * rng.normal(size=t.size)


def reference_dominant_period(t, y, floor, min_periods):
    """:func:`verdicts._dominant_period` as it was written with NumPy's own calls."""
    span = float(t[-1] - t[0])
    step = span / (t.size - 1)
    centred = t - t[0]
    residual = y - np.polyval(np.polyfit(centred, y, 1), centred)
    if not np.ptp(residual) > floor:
        return None
    size = 1 << int(math.ceil(math.log2(4 * t.size)))
    spectrum = np.abs(np.fft.rfft(residual * np.hanning(t.size), size))
    frequencies = np.fft.rfftfreq(size, step)
    band = np.flatnonzero((frequencies >= min_periods / span) & (frequencies <= 0.125 / step))
    if band.size < 3:
        return None
    peak = band[int(np.argmax(spectrum[band]))]
    if peak == band[0]:
        return None
    slower = (frequencies >= 1.0 / span) & (frequencies < min_periods / span)
    if np.any(slower) and spectrum[slower].max() > spectrum[peak]:
        return None
    return 1.0 / float(frequencies[peak])


def reference_alternating_extrema(y, distance):
    """:func:`verdicts._alternating_extrema` as it was written: the walk over the extrema."""
    maxima, _ = find_peaks(y, distance=distance)
    minima, _ = find_peaks(-y, distance=distance)
    order = np.argsort(np.concatenate([maxima, minima]), kind='stable')
    indices = np.concatenate([maxima, minima])[order]
    signs = np.concatenate([np.ones(maxima.size), -np.ones(minima.size)])[order]
    kept, kinds = [], []
    for index, sign in zip(indices, signs):
        if kinds and kinds[-1] == sign:
            if sign * y[index] > sign * y[kept[-1]]:
                kept[-1] = index
        else:
            kept.append(index)
            kinds.append(sign)
    return np.array(kept, dtype=int)


def test_the_kept_hann_window_is_np_hanning_and_read_only():
    rng = np.random.default_rng(11)
    for n in list(rng.integers(16, 20001, size=60)) + [16, 17, 20000]:
        window = verdicts._hanning(int(n))
        assert same_bits(window, np.hanning(int(n)))
        assert not window.flags.writeable
        assert verdicts._hanning(int(n)) is window  # kept
    assert verdicts._hanning.cache_info().maxsize is not None  # bounded


def test_the_trend_residual_is_np_polyfit_and_np_polyval_bit_for_bit():
    rng = np.random.default_rng(12)
    for case in range(150):
        t = random_span(rng)
        if case % 5 == 0:  # not uniform: np.polyfit's path does not assume it
            t = np.sort(t + rng.uniform(0.0, 0.3, t.size) * (t[1] - t[0]))
        times_kept = verdicts._SpanTimes(t)
        assert not times_kept.centred.flags.writeable
        centred = t - t[0]
        # Several signals on the times kept, one a strided column as assess_phase gives.
        columns = np.column_stack([random_signal(rng, t) for _ in range(3)])
        for y in (columns[:, 0], columns[:, 1], np.ascontiguousarray(columns[:, 2]),
                  np.full(t.size, rng.normal()), np.zeros(t.size)):
            expected = y - np.polyval(np.polyfit(centred, y, 1), centred)
            assert same_bits(times_kept.trend_residual(y), expected), case


def test_the_spectrum_bands_are_the_numpy_frequencies_and_masks():
    rng = np.random.default_rng(13)
    for case in range(150):
        t = random_span(rng)
        min_periods = float(rng.choice([verdicts.MIN_PERIODS, rng.uniform(1.0, 10.0)]))
        span = float(t[-1] - t[0])
        step = span / (t.size - 1)
        size, window, frequencies, read, band, slower = \
            verdicts._SpanTimes(t).bands(min_periods)
        assert size == 1 << int(math.ceil(math.log2(4 * t.size)))
        assert same_bits(window, np.hanning(t.size))
        assert same_bits(frequencies, np.fft.rfftfreq(size, step))
        assert not frequencies.flags.writeable and not band.flags.writeable
        expected_band = np.flatnonzero((frequencies >= min_periods / span)
                                       & (frequencies <= 0.125 / step))
        expected_slower = np.flatnonzero((frequencies >= 1.0 / span)
                                         & (frequencies < min_periods / span))
        assert same_bits(band + read.start, expected_band), case
        assert same_bits(slower + read.start, expected_slower), case
        # np.abs of the bins read is the bins read of np.abs (taken element by element).
        spectrum = np.fft.rfft(random_signal(rng, t) * window, size)
        assert same_bits(np.abs(spectrum[read]), np.abs(spectrum)[read]), case
        cut = slice(int(rng.integers(0, spectrum.size)), int(rng.integers(0, spectrum.size + 1)))
        assert same_bits(np.abs(spectrum[cut]), np.abs(spectrum)[cut]), case


def test_the_dominant_period_is_the_reference_with_and_without_times_kept():
    rng = np.random.default_rng(14)
    found = 0
    for case in range(200):
        t = random_span(rng)
        times_kept = verdicts._SpanTimes(t)
        for _ in range(2):
            y = random_signal(rng, t)
            floor = verdicts.AMPLITUDE_FLOOR * float(np.max(np.abs(y)))
            expected = reference_dominant_period(t, y, floor, verdicts.MIN_PERIODS)
            alone = verdicts._dominant_period(t, y, floor, verdicts.MIN_PERIODS)
            kept = verdicts._dominant_period(t, y, floor, verdicts.MIN_PERIODS, times_kept)
            assert repr(alone) == repr(kept) == repr(expected), case
            found += expected is not None
    assert 100 < found < 400  # both outcomes are exercised


def test_the_alternating_extrema_are_the_walk_over_the_extrema():
    rng = np.random.default_rng(15)
    for case in range(400):
        t = random_span(rng, high=5000)
        y = random_signal(rng, t)
        if case % 3 == 0:  # ties and plateaus: of equal extrema the walk keeps the first
            y = np.round(y / (np.ptp(y) or 1.0) * rng.integers(2, 40)) * 0.5
        distance = int(rng.integers(1, 60))
        assert same_bits(verdicts._alternating_extrema(y, distance),
                         reference_alternating_extrema(y, distance)), case
    assert same_bits(verdicts._alternating_extrema(np.ones(20), 1), np.array([], dtype=int))


def test_max_abs_and_peak_to_peak_from_one_max_and_one_min():
    rng = np.random.default_rng(16)
    for case in range(300):
        y = random_signal(rng, random_span(rng))
        if case % 4 == 0:
            y = -np.abs(y) if case % 8 else np.abs(y)
        highest, lowest = float(np.max(y)), float(np.min(y))
        assert same_bits(max(highest, -lowest), float(np.max(np.abs(y))))
        assert same_bits(highest - lowest, float(np.ptp(y)))


def test_envelope_fits_are_those_of_the_reference_helpers_and_of_shared_times(monkeypatch):
    """envelope_fit against itself with the reference helpers put back, and each signal of a
    phase fitted on the phase's shared times against the signal fitted alone."""
    rng = np.random.default_rng(17)
    cases = []
    for case in range(120):
        t = random_span(rng, low=10)
        signals = [random_signal(rng, t) for _ in range(3)]
        rest = signals[0].copy()
        rest[t.size // 2:] = rest[t.size // 2]  # came to rest: fitted on a prefix
        signals += [rest, rng.normal() * np.exp(-rng.uniform(0.1, 5.0) * (t - t[0]))]
        cases.append((t, signals))
    fitted = []
    for t, signals in cases:
        shared = verdicts._SharedTimes(t) if t.size >= 16 else None
        for y in signals:
            alone = envelope_fit(t, y)
            assert repr(verdicts._envelope_fit(t, y, shared)) == repr(alone)
            fitted.append(repr(alone))
    assert len({fit.split(',')[0] for fit in fitted}) >= 4  # several trends exercised
    monkeypatch.setattr(verdicts, '_dominant_period',
                        lambda t, y, floor, periods, times=None:
                        reference_dominant_period(t, y, floor, periods))
    monkeypatch.setattr(verdicts, '_alternating_extrema', reference_alternating_extrema)
    reference = [repr(envelope_fit(t, y)) for t, signals in cases for y in signals]
    assert reference == fitted


def test_plant_stop_finds_the_first_sample_not_finite_as_the_stacked_state_does():
    rng = np.random.default_rng(18)
    for case in range(60):
        run = contact_run(duration=2.0)
        for _ in range(int(rng.integers(0, 3))):
            name = str(rng.choice(['theta', 'theta_dot', 'x', 'x_dot', 'force', 'q', 'q_dot']))
            getattr(run, name)[int(rng.integers(0, run.t.size))] = \
                rng.choice([np.nan, np.inf, -np.inf])
        state = np.column_stack([run.theta, run.theta_dot, run.x, run.x_dot, run.force,
                                 run.q, run.q_dot])
        bad = np.flatnonzero(~np.all(np.isfinite(state), axis=1))
        expected = f'state not finite from t = {run.t[bad[0]]:.6g} s' if bad.size else None
        assert plant_stop(run) == expected, case


def test_rows_finite_is_np_all_of_np_isfinite_along_the_rows():
    rng = np.random.default_rng(19)
    for case in range(200):
        array = rng.normal(size=(int(rng.integers(0, 3000)), int(rng.integers(0, 7))))
        for _ in range(int(rng.integers(0, 20))):
            if array.size:
                array.flat[int(rng.integers(0, array.size))] = \
                    rng.choice([np.nan, np.inf, -np.inf])
        view = array[int(rng.integers(0, 5)):]  # a slice, as assess_phase gives
        assert same_bits(verdicts._rows_finite(view), np.all(np.isfinite(view), axis=1)), case
