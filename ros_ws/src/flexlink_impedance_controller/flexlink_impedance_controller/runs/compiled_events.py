"""The plant's contact-change step, compiled: :meth:`FlexiblePlant._step_with_events` bit for bit.

A plant step whose sub-grid shows a contact change locates every regime change inside the step
and continues in the other regime from there (``flexlink_plant/plant.py``). This module is the
same search in numba, written statement for statement as the reference so that the compiled
engine (:mod:`.compiled_engine`) no longer hands such a step back to Python:

- the exact solution inside the step, ``exp(M t) w``, is the product of the plant's binary
  levels (:func:`flexlink_plant.plant.moved_state`: ``n = int(t * scale)``, the level of each
  set bit from the largest down, one ``np.dot`` each);
- the event rows and their slopes are one product with the plant's ``_event_stack``;
- the sub-grid of a horizon, the first exit (``FlexiblePlant._first_exit``) and the
  safeguarded Newton search (:func:`flexlink_plant.contact.locate_crossing`) use the same
  scalar expressions in the same order (Python's ``min``/``max`` written as the conditional
  they are, ``np.minimum`` as a NaN-propagating minimum).

The products are BLAS ``dgemv`` calls on the same matrices as NumPy's ``@`` in the reference;
:func:`.blas_check.blas_agrees` checks that the two builds agree on their shapes.

:func:`event_step` returns a status instead of raising: the caller hands the step back to the
reference (which then raises or stops the plant as it always did) when the search does not
finish here (more than 64 changes in a step, a search that does not converge).
"""

import math

from numba import njit
import numpy as np

__all__ = ['event_step', 'EVENT_DONE', 'EVENT_TOO_MANY', 'EVENT_NOT_LOCATED']

#: Status of :func:`event_step`.
EVENT_DONE, EVENT_TOO_MANY, EVENT_NOT_LOCATED = 0, 1, 2
# Kinds of a first exit.
_NONE, _AT, _MOVED, _FAILED = 0, 1, 2, 3


@njit(cache=True)
def _margin(penetration, scaled_force):
    """``np.minimum`` of two floats (NaN when either is NaN): contact.contact_margin."""
    if penetration != penetration or scaled_force != scaled_force:
        return math.nan
    return penetration if penetration < scaled_force else scaled_force


@njit(cache=True)
def _moved(levels, scale, n_levels, w, t):
    """``moved_state``: the levels of the bits of ``int(t * scale)``, largest first."""
    n = int(t * scale)
    state = w.copy()
    spare = np.empty(w.size)
    for i in range(n_levels + 1):
        if (n >> (n_levels - i)) & 1:
            np.dot(levels[i], state, spare)
            state, spare = spare, state
    return state


@njit(cache=True)
def _evaluate(levels, scale, n_levels, stack, free, w, tau):
    """The reference's ``exit_function``: (event value, its slope, state) at ``tau``."""
    moved = _moved(levels, scale, n_levels, w, tau)
    rows = np.empty(stack.shape[0])
    np.dot(stack, moved, rows)
    if free:
        penetration, force = rows[0], rows[1]
        active = 0 if penetration <= force else 1
        return _margin(penetration, force), rows[2 + active], moved
    return rows[0], rows[1], moved


@njit(cache=True)
def _locate(levels, scale, n_levels, stack, free, w, low, high, low_value, high_value,
            tolerance):
    """``contact.locate_crossing`` with the reference's ``exit_function``: (found, t, state)."""
    width = high - low
    ratio = low_value / (low_value - high_value) if low_value != high_value else 0.5
    clipped = 0.05 if 0.05 > ratio else ratio  # max(ratio, 0.05)
    clipped = 0.95 if 0.95 < clipped else clipped  # min(..., 0.95)
    t = low + width * clipped
    low_sign = low_value > 0.0
    for _ in range(200):
        value, slope, state = _evaluate(levels, scale, n_levels, stack, free, w, t)
        if value == 0.0:
            return True, t, state
        if (value > 0.0) == low_sign:
            low = t
        else:
            high = t
        if high - low <= tolerance:
            return True, t, state
        step = -value / slope if slope != 0.0 else math.inf
        if abs(step) <= 0.5 * tolerance:
            step += math.copysign(0.5 * tolerance, step)
        t = t + step
        if not (low < t < high):
            t = 0.5 * (low + high)
    return False, t, w


@njit(cache=True)
def _first_exit(levels, scale, n_levels, stack, free, w, values, times, just_switched,
                min_dwell, tolerance):
    """``FlexiblePlant._first_exit``: (kind, time from the horizon's start, state)."""
    at_start = np.empty(stack.shape[0])
    np.dot(stack, w, at_start)
    count = times.size
    index = -1
    if free:
        start = _margin(at_start[0], at_start[1])
        for i in range(count):
            if _margin(values[0, i], values[1, i]) > 0.0:
                index = i
                break
    else:
        start = at_start[0]
        for i in range(count):
            if values[0, i] < 0.0:
                index = i
                break
    if index < 0:
        return _NONE, 0.0, w
    high_value = _margin(values[0, index], values[1, index]) if free else values[0, index]
    low = 0.0 if index == 0 else times[index - 1]
    high = times[index]
    if just_switched and index == 0:
        low = min_dwell
    if low > 0.0:
        low_value = _evaluate(levels, scale, n_levels, stack, free, w, low)[0]
    else:
        low_value = start
    if (free and low_value > 0.0) or (not free and low_value < 0.0):
        return _NONE, 0.0, w
    if low_value == 0.0:
        if just_switched:
            return _NONE, 0.0, w
        return _AT, (min_dwell if min_dwell > low else low), w
    found, t, state = _locate(levels, scale, n_levels, stack, free, w, low, high, low_value,
                              high_value, tolerance)
    if not found:
        return _FAILED, t, w
    return _MOVED, t, state


@njit(cache=True)
def event_step(w, regime, out, step_s, count_free, count_contact, levels_free, levels_contact,
               stack_free, stack_contact, fastest_free, fastest_contact, scale, n_levels,
               min_dwell, tolerance):
    """One plant step with contact changes, as ``FlexiblePlant._step_with_events``.

    Parameters
    ----------
    w : ndarray
        The augmented state at the start of the step, the step's command in place.
    regime : int
        0 free, 1 contact, at the start of the step.
    out : ndarray
        ``stacked[regime] @ w`` (the state after a full step and the sub-grid event rows).
    step_s : float
        The plant step [s].
    count_free, count_contact : int
        Sub-grid points of a full step per regime.
    levels_free, levels_contact : ndarray, shape (n_levels + 1, m, m)
        The plant's binary levels per regime.
    stack_free, stack_contact : ndarray
        The plant's ``_event_stack`` per regime.
    fastest_free, fastest_contact : float
        The plant's ``_fastest`` per regime [1/s].
    scale : float
        ``2**n_levels / step_s`` [1/s].
    n_levels : int
    min_dwell, tolerance : float
        The plant's ``_MIN_DWELL`` and ``EVENT_TOLERANCE`` [s].

    Returns
    -------
    (int, ndarray, int, int)
        Status (:data:`EVENT_DONE` or why not), the augmented state at the end of the step
        (unchecked: the caller applies the bound), the regime there and the number of
        contact changes located.
    """
    aug = w.size
    remaining = step_s
    elapsed = 0.0
    just_switched = False
    changes = 0
    done = False
    for attempt in range(64):
        free = regime == 0
        levels = levels_free if free else levels_contact
        stack = stack_free if free else stack_contact
        n_rows = 2 if free else 1
        if attempt == 0:
            count = count_free if free else count_contact
            times = np.empty(count)
            for i in range(count):
                times[i] = (step_s * float(i + 1)) / float(count)
            values = np.empty((n_rows, count))
            for r in range(n_rows):
                for i in range(count):
                    values[r, i] = out[aug + 1 + r * count + i]
            end = out[:aug].copy()
        else:
            fastest = fastest_free if free else fastest_contact
            count = max(2, int(math.ceil(remaining * fastest / (math.pi / 4.0))) + 1)
            times = np.empty(count)
            for i in range(count):
                times[i] = (remaining * float(i + 1)) / float(count)
            values = np.empty((n_rows, count))
            rows = np.empty(stack.shape[0])
            end = w
            for i in range(count):
                end = _moved(levels, scale, n_levels, w, times[i])
                np.dot(stack, end, rows)
                for r in range(n_rows):
                    values[r, i] = rows[r]
        kind, crossing, moved = _first_exit(levels, scale, n_levels, stack, free, w, values,
                                            times, just_switched, min_dwell, tolerance)
        if kind == _NONE:
            w = end
            done = True
            break
        if kind == _FAILED:
            return EVENT_NOT_LOCATED, w, regime, changes
        w = _moved(levels, scale, n_levels, w, crossing) if kind == _AT else moved
        elapsed += crossing
        remaining = step_s - elapsed
        regime = 1 if regime == 0 else 0
        changes += 1
        just_switched = True
        if remaining <= min_dwell:
            done = True
            break
    if not done:
        return EVENT_TOO_MANY, w, regime, changes
    return EVENT_DONE, w, regime, changes
