"""Compiled batch engine: the steps of :func:`.reference_engine.run_resolved`, bit for bit.

The reference loop spends about 15 us per 1 ms step in Python calls around a few hundred
flops. This engine runs the ordinary steps in one numba-compiled function and hands every
other step back to the reference objects:

- **compiled** (``_advance``): the plant's measurement rows, the contact-force counting of the
  scenario's free phase, x_d(t), the control law (each built-in law's copy,
  :mod:`.compiled_laws`), the command gate, the plant step without a regime change and the
  plant step with contact changes (the plant's own event search, :mod:`.compiled_events`).
  Each is the reference's own arithmetic in the reference's order: the matrix-vector
  products are ``np.dot`` on the plant's and the law's own matrices, which numba sends to the
  same BLAS ``dgemv`` (``ddot`` for two vectors) that NumPy's ``@`` uses; the scalar
  expressions are written term for term as in the laws and ``plant.py`` (numba keeps IEEE
  semantics: no fast-math, no contraction into fused multiply-adds).
- **reference** (``FlexiblePlant.step``, ``ControllerCore.compute``, ``ScenarioSchedule``):
  a step leaving ``state.max_abs`` or turning non-finite, a contact-change step whose search
  does not finish in the compiled copy (more than 64 changes, no convergence: never seen), the
  step where contact detection completes (gains validated and staged, design swapped with
  bumpless transfer, x_d switched), a non-finite command, a control step with a staged
  design, and the first control instant of a law the core resets with its first measurement
  (``collocated_pd``). ``run.metadata['hand_backs']`` counts these steps by cause,
  ``run.metadata['compiled_contact_changes']`` the contact changes located compiled.

The engine reads and writes the plant and the law through their typed state interfaces only:
:meth:`FlexiblePlant.stepping_data` (the matrices of its step), ``augmented_state``,
``regime`` and ``resume`` (the state between compiled stretches); the law's
``compiled_form`` (its gains, matrix and predictor), ``running_state`` and ``resume``
(:class:`~flexlink_impedance_controller.control.law_interface.CompiledInstant`: the law after
the last instant its compiled copy computed, as its own ``command`` would have left it). A
user's law has no compiled form: :func:`run_resolved_point` runs the reference engine for it
and says so once.

NumPy and SciPy ship their own OpenBLAS builds (here 0.3.31 and 0.3.30); that they agree bit
for bit on these products is checked once per process and shape (:func:`blas_agrees`,
:func:`dots_agree`; a warning when they do not, and the results then differ from the
reference in the last bits of a product). The results are therefore bit-identical to the
reference engine: ``tests/unit/flexlink_impedance_controller/runs/test_compiled_engine.py``
checks every array of case (a), of runs with many contact events, of case (c) K = 8 over its
divergence with command-gate hits (against ``run_batch`` up to the first refused command,
against a plain gated loop over the reference objects throughout) and of the two baseline
laws. Fusing plant and controller into one matrix per step would change the summation order
and is not done: see ``bench/README.md`` for its measured floor.

Semantics this engine follows (the reference engine's):

- **command gate**: a non-finite command, or ``|u| > command.max_abs``, is refused and the last
  valid command (initially the plant's 0.0) is held for that step; refusals are counted in
  ``run.metadata['refused_commands']``. ``run.u`` is the command the controller computed (as
  the ``command`` topic carries it), the hub torque ``run.tau`` uses the command applied.
- **sampling**: the controller computes only at plant steps whose time is a whole multiple of
  ``control.period`` (a whole multiple of ``plant.step``); in between the plant holds the last
  applied command and ``u``, ``s``, ``eta``, ``impedance_error`` are NaN at those steps.
- a command the law cannot compute (a non-finite u) is refused like a non-finite one; the
  law's states are then left as they were.
- **command delay** (``control.delay_steps = 1``, the sliding-mode law only): the law runs on
  its one-step prediction (written term for term, the product on the law's own predictor
  matrix), the command computed at one control instant is gated and applied at the next (the
  first instant applies the held command), the controller's outputs ``u``, ``s``, ``eta``,
  ``impedance_error`` are shown at the step their command applies, and a refused switch ends
  the run one control instant later.
"""

import math
import sys
from typing import Callable, Sequence
import warnings

from flexlink_msgs_py.lockstep import CommandFault
from flexlink_plant.contact import CONTACT, FREE
from flexlink_plant.plant import (
    EVENT_LEVELS, EVENT_MIN_DWELL, EVENT_TOLERANCE, PlantDiverged,
    plant_from_values, Regime)
import numpy as np
from numba import njit

from flexlink_impedance_controller.runs.data import RunData
from flexlink_impedance_controller.runs.reference_engine import (
    apply_actions, BatchResult, build_resolved, BuiltRun, run_resolved)
from flexlink_impedance_controller.runs.blas_check import blas_agrees, dots_agree
from flexlink_impedance_controller.runs.compiled_events import EVENT_DONE, event_step
from flexlink_impedance_controller.runs.compiled_laws import (
    collocated_command, lqr_command, sliding_mode_command)
from flexlink_impedance_controller.runs.engines import law_not_compiled
from flexlink_impedance_controller.design.errors import DesignError
from flexlink_impedance_controller.control.law_interface import (
    CompiledForm, CompiledInstant, CompiledKind, DEFAULT_LAW, Desired, Measurement)
from flexlink_impedance_controller.runs.parameters import resolve_run, RunParameters
from flexlink_impedance_controller.control.core import ControllerCore
from flexlink_impedance_controller.scenario.schema import Scenario, TrajectoryKind
from flexlink_impedance_controller.scenario.schedule import Phase

__all__ = ['build_run', 'run_fast', 'run_fast_resolved', 'run_built', 'blas_agrees',
           'needs_compiling', 'warm_up']


# Why _advance returned.
_END, _FULL, _PLANT = 0, 1, 2
# Counters of _advance (``causes``): the steps handed back to the reference objects by cause,
# and the contact changes the compiled search located.
(_BY_DETECTION, _BY_STAGED, _BY_NON_FINITE, _BY_BOUND, _BY_CONTACT, _BY_LAW_START, _LOCATED,
 _EVENT_STEPS) = range(8)
#: Names of the hand-back causes in ``run.metadata['hand_backs']`` (``law_start``: the first
#: control instant of a law that the core resets with its first measurement).
HAND_BACK_CAUSES = {'detection': _BY_DETECTION, 'staged_design': _BY_STAGED,
                    'non_finite_command': _BY_NON_FINITE, 'plant_bound': _BY_BOUND,
                    'contact_change': _BY_CONTACT, 'law_start': _BY_LAW_START}
# Slots of the scalar state vector shared with _advance. With control.delay_steps = 1:
# _QUEUED is the command computed at the last control instant, to be gated and applied at the
# next, and _HAS_QUEUED 0 until the first one is computed (the first instant applies the held
# command). _NON_FINITE counts the refusals (of the _REFUSED ones) of a non-finite command.
(_VALID, _COUNT, _REGIME, _REFUSED, _QUEUED, _HAS_QUEUED, _NON_FINITE) = range(7)
# The built-in laws' compiled copies (CompiledKind), as constants of the kernel.
_SLIDING_MODE = int(CompiledKind.SLIDING_MODE)
_COLLOCATED_PD = int(CompiledKind.COLLOCATED_PD)
# Slots of ``last_in``: the index of the last control instant computed compiled (-1: none
# since the law was last resumed), then the law's running states it started from.
_LAST_STEP, _LAST_BEFORE = 0, 1


@njit(cache=True)
def _advance(k, n_steps, step_ns, duration_ns, control_every, pending, fresh, w, n_states,
             bound, stacked_free, count_free, stacked_contact, count_contact, wall_active,
             measure_rows, kind, law_state, gains, rows, n_design, delay, predict, detect,
             threshold, debounce, ramp, desired, max_abs, scalars, last_in, states, times, xs,
             x_dots, forces, x_ds, x_d_dots, x_d_ddots, us, applied, surfaces, etas, imps,
             step_s, levels_free, levels_contact, events_free, events_contact, fastest_free,
             fastest_contact, level_scale, n_levels, min_dwell, tolerance, causes):
    """Run steps k, k + 1, ... until one needs the reference objects; return (k, why).

    The law is the built-in one ``kind`` names (:mod:`.compiled_laws`), on its gains, rows,
    predictor and running states ``law_state`` (advanced in place). A step with contact
    changes runs :func:`.compiled_events.event_step` (the plant's own search); ``causes``
    counts the steps handed back by cause and the contact changes located.
    """
    size = n_states + 2
    n = (n_states - 2) // 2
    # Work arrays of the laws' copies (np.dot with out: the same BLAS call, no allocation).
    z = np.empty(2 * n_design + 3)
    predictor_in = np.empty(2 * n_design + 5)
    predicted = np.empty(2 * n_design + 2)
    product = np.empty(3)
    error = np.empty(n_states)
    law_out = np.empty(3)
    before = np.empty(law_state.size)
    measured = np.empty(3)
    out_free = np.empty(stacked_free.shape[0])
    out_contact = np.empty(stacked_contact.shape[0])
    while k < n_steps:
        regime = int(scalars[_REGIME])
        # 1. The plant's state of step k (FlexiblePlant.measurements).
        np.dot(measure_rows, w, measured)
        x, x_dot, f = measured[0], measured[1], measured[2]
        if regime == 1:
            force = f if f > 0.0 else 0.0
        else:
            force = 0.0
        for i in range(n_states):
            states[i, k] = w[i]
        t_s = (k * step_ns) * 1e-9
        times[k] = t_s
        xs[k] = x
        x_dots[k] = x_dot
        forces[k] = force
        # 2. The schedule's contact detection (free phase): the completing step is the
        # reference's (after the command of step k, gains validated and switched for k + 1).
        if detect:
            if force > threshold:
                scalars[_COUNT] += 1.0
            else:
                scalars[_COUNT] = 0.0
            if scalars[_COUNT] >= debounce:
                causes[_BY_DETECTION] += 1
                return k, _FULL
        if k * step_ns >= duration_ns:
            return k, _END
        # 3. x_d(t_k) (DesiredTrajectory.evaluate).
        if ramp:
            x_d, x_d_dot, x_d_ddot = desired[0] + desired[1] * t_s, desired[1], 0.0
        else:
            x_d, x_d_dot, x_d_ddot = desired[2], 0.0, 0.0
        x_ds[k] = x_d
        x_d_dots[k] = x_d_dot
        x_d_ddots[k] = x_d_ddot
        # 4. The law at control steps (its compiled copy), then the command gate.
        if k % control_every == 0:
            if pending:
                causes[_BY_STAGED] += 1
                return k, _FULL
            if fresh:  # the core resets the law with this first measurement
                causes[_BY_LAW_START] += 1
                return k, _FULL
            for i in range(law_state.size):
                before[i] = law_state[i]
            if kind == _SLIDING_MODE:
                u = sliding_mode_command(law_state, gains, rows, predict, delay, n_design, n,
                                         w, x, x_dot, force, x_d, x_d_dot, x_d_ddot, z,
                                         predictor_in, predicted, product, law_out)
            elif kind == _COLLOCATED_PD:
                u = collocated_command(law_state, gains, w[0], w[n + 1], x, x_dot, force, x_d,
                                       x_d_dot, x_d_ddot, law_out)
            else:
                u = lqr_command(law_state, gains, rows, n, w, x, x_dot, force, x_d, x_d_dot,
                                x_d_ddot, error, law_out)
            if not math.isfinite(u):
                causes[_BY_NON_FINITE] += 1
                return k, _FULL
            us[k] = u
            surfaces[k] = law_out[0]
            imps[k] = law_out[1]
            etas[k] = law_out[2]
            last_in[_LAST_STEP] = k
            for i in range(law_state.size):
                last_in[_LAST_BEFORE + i] = before[i]
            if delay:
                # The gate takes the command queued at the last instant; u waits a period.
                gated = scalars[_HAS_QUEUED] != 0.0
                candidate = scalars[_QUEUED]
                scalars[_QUEUED] = u
                scalars[_HAS_QUEUED] = 1.0
            else:
                gated = True
                candidate = u
            if gated:
                if abs(candidate) <= max_abs:
                    scalars[_VALID] = candidate
                else:
                    scalars[_REFUSED] += 1.0
                    if not math.isfinite(candidate):  # a NaN queued by the reference step
                        scalars[_NON_FINITE] += 1.0
        command = scalars[_VALID]
        applied[k] = command
        # 5. The plant step without a regime change (FlexiblePlant.step).
        w[n_states] = command
        if regime == 1:
            out = out_contact
            np.dot(stacked_contact, w, out)
            count = count_contact
        else:
            out = out_free
            np.dot(stacked_free, w, out)
            count = count_free
        for i in range(out.size):
            if math.isnan(out[i]):
                causes[_BY_BOUND] += 1
                return k, _PLANT
        if wall_active:
            grid = out[size + 1:]
            if regime == 1:
                inside = True
                for i in range(grid.size):
                    if grid[i] < 0.0:
                        inside = False
            else:
                inside = True
                for i in range(count):
                    if grid[i] > 0.0 and grid[count + i] > 0.0:
                        inside = False
            if not inside:
                # FlexiblePlant._step_with_events, compiled; the step goes back to the
                # reference when the search does not finish or the state leaves the bound
                # (the reference then stops the plant with its own message).
                status, moved, moved_regime, changes = event_step(
                    w, regime, out, step_s, count_free, count_contact, levels_free,
                    levels_contact, events_free, events_contact, fastest_free,
                    fastest_contact, level_scale, n_levels, min_dwell, tolerance)
                if status != EVENT_DONE:
                    causes[_BY_CONTACT] += 1
                    return k, _PLANT
                # FlexiblePlant._finish_step: the bound on the state and on the tip.
                np.dot(measure_rows, moved, measured)
                within = abs(measured[0]) <= bound
                for i in range(n_states):
                    if not abs(moved[i]) <= bound:
                        within = False
                if not within:
                    causes[_BY_BOUND] += 1
                    return k, _PLANT
                for i in range(size):
                    w[i] = moved[i]
                scalars[_REGIME] = float(moved_regime)
                causes[_LOCATED] += changes
                causes[_EVENT_STEPS] += 1
                k += 1
                continue
        total = 0.0
        for i in range(n_states):
            value = out[i]
            if value > bound or value < -bound:
                causes[_BY_BOUND] += 1
                return k, _PLANT
            total += value
        if abs(out[size]) > bound or not math.isfinite(total):
            causes[_BY_BOUND] += 1
            return k, _PLANT
        for i in range(size):
            w[i] = out[i]
        k += 1
    return k, _END


#: Compilation of the engine's kernels where numba has no cache of them yet [s]: measured
#: 21.5 s here on 2 cores shared with other jobs (load average 11).
COMPILE_TIME_S = 20


def _kernels():
    # _advance's cache holds what it calls (compiled_events.event_step, compiled_laws).
    from flexlink_impedance_controller.runs.blas_check import _compiled_dots, _compiled_products
    return (_advance, _compiled_products, _compiled_dots)


def needs_compiling() -> bool:
    """True when the next compiled run compiles its kernels (numba has no usable cache).

    The kernels are compiled once per environment (``cache=True``: numba keeps them next to
    the sources, keyed by the source's stamp) and loaded from there by every later process.
    """
    for kernel in _kernels():
        if kernel.signatures:
            continue  # compiled or loaded in this process
        try:
            index = kernel._cache._cache_file._load_index()
        except Exception:  # numba's cache layout: not ours to rely on; say so rather than not
            return True
        if not index:
            return True
    return False


def warm_up(notice: Callable[[str], object] | None = None) -> None:
    """Compile (once per environment) or load the compiled kernels into this process.

    Worker processes forked afterwards inherit them. ``notice(text)`` is called first when
    they have to be compiled, which takes about :data:`COMPILE_TIME_S`.
    """
    if notice is not None and needs_compiling():
        notice(f'compiling the fast engine (once per environment, ~{COMPILE_TIME_S} s)...')
    empty, one, square = np.empty(0), np.zeros(1), np.zeros((1, 1))
    # The argument types of run_built's call (one signature: a second would compile again).
    cube = np.zeros((1, 1, 1))
    _advance(0, 0, 1, 0, 1, False, False, one, 0, 1.0, square, 0, square, 0, False, square,
             0, one, one, square, 0, 0, square, False, 0.0, 1.0, False, one, 1.0, one, one,
             square, empty, empty, empty, empty, empty, empty, empty, empty, empty, empty,
             empty, empty, 1.0, cube, cube, square, square, 1.0, 1.0, 1.0, 0, 0.0, 0.0,
             np.zeros(len(HAND_BACK_CAUSES) + 2, dtype=np.int64))
    _kernels()[1](square, square)
    _kernels()[2](one, square)


class _ReusingCore(ControllerCore):
    """A :class:`ControllerCore` whose validations are remembered in this process.

    ``validate`` is a pure function of the parameter values; a sweep validates the same
    values (the contact gains, a free-phase set shared along an axis) many times. The cache
    holds at most ``LIMIT`` results (design, analysis, warnings or the refusal).
    """

    LIMIT = 512
    _cache: dict = {}

    def validate(self, values):
        key = repr(sorted(values.items()))
        found = self._cache.get(key)
        if found is None:
            try:
                found = super().validate(values)
            except DesignError as error:
                found = error
            if len(self._cache) >= self.LIMIT:
                self._cache.clear()
            self._cache[key] = found
        if isinstance(found, DesignError):
            raise DesignError(str(found))
        design, analysis, warnings = found
        return design, analysis, list(warnings)


#: Plants kept per process by :func:`_reused_plant` (a sweep axis of plant values: one each).
PLANT_LIMIT = 128
_PLANTS: dict = {}


def _reused_plant(plant_values):
    """A fresh plant for ``plant_values``: a copy of one built once in this process.

    Building a plant (the modal model, both regimes' propagators and their sub-step grids)
    is a pure function of its values; a sweep builds the same plant at every point of an
    axis that leaves it unchanged. The copy is the plant :func:`plant_from_values` builds,
    array for array (the same computation, done once), in its initial state
    (:meth:`FlexiblePlant.copy`: the matrices shared, the state its own).
    """
    key = repr(sorted(plant_values.items()))
    prototype = _PLANTS.get(key)
    if prototype is None:
        prototype = plant_from_values(plant_values)
        if len(_PLANTS) >= PLANT_LIMIT:
            _PLANTS.clear()
        _PLANTS[key] = prototype
    return prototype.copy()


def build_run(scenario: Scenario, sets: Sequence[str] = (), duration: float | None = None,
              params_file: str | None = None, reuse_designs: bool = False) -> BuiltRun:
    """Resolve the parameters and build plant, controller and schedule of one run.

    The parameters take the one route of both engines
    (:func:`~flexlink_impedance_controller.runs.parameters.resolve_run`).

    Parameters
    ----------
    scenario : Scenario
    sets : sequence of str
        ``name=value`` overrides.
    duration : float, optional
        Simulated duration [s] replacing the scenario's.
    params_file : path, optional
        ROS parameter file.
    reuse_designs : bool
        For sweeps: remember validated designs and built plants in this process, and do not
        write the effective scenario's YAML text (``scenario.raw_text`` is ''); the same
        run, without designing the same values or building the same plant twice.

    Returns
    -------
    BuiltRun

    Raises
    ------
    DesignError
        When the free-phase gains are refused.
    ParameterError, ScenarioError
        For a bad override, duration or parameter file.
    """
    if not isinstance(scenario, Scenario):
        raise TypeError(f'scenario must be a Scenario, found {type(scenario).__name__}')
    parameters = resolve_run(scenario, sets, params_file, duration,
                             check_design=not reuse_designs, with_text=not reuse_designs)
    return _built(parameters, reuse_designs)


def _built(parameters: RunParameters, reuse_designs: bool) -> BuiltRun:
    """:func:`.reference_engine.build_resolved`, with this process's designs and plants
    reused when ``reuse_designs`` (see :func:`build_run`)."""
    if reuse_designs:
        return build_resolved(parameters, make_plant=_reused_plant, make_core=_ReusingCore)
    return build_resolved(parameters)


#: Laws the compiled engine has said it falls back for (one line per law and process).
_FALLBACK_SAID: set = set()


def run_resolved_point(parameters: RunParameters, reuse_designs: bool = False) -> BatchResult:
    """Resolved parameters on the compiled engine, or on the reference for another law.

    Parameters
    ----------
    parameters : RunParameters
        From :func:`~flexlink_impedance_controller.runs.parameters.resolve_run`.
    reuse_designs : bool
        See :func:`build_run`.

    Returns
    -------
    BatchResult
        As :func:`run_fast`; a law other than the built-in ones runs on
        :func:`.reference_engine.run_resolved` (said once per law and process, on stderr).
    """
    name = parameters.controller.get('controller.law', DEFAULT_LAW)
    reason = law_not_compiled(name)
    if reason is None:
        return run_built(_built(parameters, reuse_designs))
    if name not in _FALLBACK_SAID:
        _FALLBACK_SAID.add(name)
        print(f'{reason}; running the reference engine', file=sys.stderr, flush=True)
    result = run_resolved(parameters)
    result.run.metadata['refused_commands'] = sum(result.faults.values())
    return result


def _control_every(controller, step_ns):
    """Plant steps per control period; the period must be a whole multiple of the step."""
    period = float(controller.values['control.period'])
    period_ns = int(round(period * 1e9))
    if period_ns <= 0 or abs(period_ns - period * 1e9) > 1e-3 or period_ns % step_ns:
        raise ValueError(f'control.period must be a whole multiple of plant.step = '
                         f'{step_ns * 1e-9:g} s, found {period!r} s')
    return period_ns // step_ns


def _compiled_form(controller: ControllerCore) -> CompiledForm:
    """The law's compiled form; a ValueError for a law that has none (not a built-in)."""
    form = controller.law.compiled_form()
    if form is None:
        raise ValueError(f'controller.law = {controller.law_name}: no compiled form (the '
                         'compiled engine runs the built-in laws only)')
    return form


def _run_length(forces, k, threshold, limit):
    """Consecutive steps up to k (at most ``limit``) whose force counts for detection."""
    count = 0
    while count < limit and k - count >= 0 and forces[k - count] > threshold:
        count += 1
    return count


def run_fast(scenario: Scenario, sets: Sequence[str] = (), duration: float | None = None,
             params_file: str | None = None, *, reuse_designs: bool = False) -> BatchResult:
    """Run ``scenario`` with the compiled engine; same result as
    :func:`.reference_engine.run_batch`.

    Parameters
    ----------
    scenario : Scenario
        From :func:`flexlink_impedance_controller.scenario.schema.load_scenario`.
    sets : sequence of str
        ``name=value`` overrides of plant or controller parameters.
    duration : float, optional
        Simulated duration [s] replacing the scenario's.
    params_file : path, optional
        ROS parameter file (sections ``/**``, ``flexlink_plant``, ``impedance_controller``).
    reuse_designs : bool
        See :func:`build_run`.

    Returns
    -------
    BatchResult
        ``run.metadata['engine']`` is ``'fast'``; ``run.metadata['refused_commands']`` counts
        the commands the gate refused.
    """
    if not isinstance(scenario, Scenario):
        raise TypeError(f'scenario must be a Scenario, found {type(scenario).__name__}')
    parameters = resolve_run(scenario, sets, params_file, duration,
                             check_design=not reuse_designs, with_text=not reuse_designs)
    return run_resolved_point(parameters, reuse_designs)


def run_fast_resolved(parameters: RunParameters) -> BatchResult:
    """:func:`run_fast` of resolved parameters: the compiled twin of
    :func:`.reference_engine.run_resolved`.

    Parameters
    ----------
    parameters : RunParameters
        From :func:`~flexlink_impedance_controller.runs.parameters.resolve_run` (with its design
        check: the engine starts from the checked design, as the reference does).

    Returns
    -------
    BatchResult
    """
    return run_built(build_resolved(parameters))


def run_built(built: BuiltRun) -> BatchResult:
    """Run a :class:`~.reference_engine.BuiltRun` (:func:`build_run`,
    :func:`.reference_engine.build_resolved`) to its end.

    The plant and the law are read and written through their typed state interfaces only:
    :meth:`FlexiblePlant.stepping_data`, ``augmented_state``, ``regime``, ``resume``, and the
    law's ``compiled_form``, ``running_state``, ``resume``.

    Returns
    -------
    BatchResult
        As :func:`run_fast`.

    Raises
    ------
    ValueError
        When the law has no compiled form (not a built-in law).
    """
    scenario, plant, controller, schedule = (built.scenario, built.plant, built.controller,
                                             built.schedule)
    plant_values, controller_values = built.plant_values, built.controller_values
    max_abs = float(plant_values['command.max_abs'])
    step_ns = plant.step_ns
    n_states = plant.n_states
    n_modes = plant.model.n_modes
    duration_ns = int(round(scenario.duration_s * 1e9))
    n_steps = duration_ns // step_ns + 1
    # One row per state (each state's series contiguous, the run's arrays views of these).
    # The plant's series are written at every step a run records (by _advance at the top of
    # each step, by the reference steps below), x_d' and x_d'' at every step the law may
    # read back (sync_law): not filled first. What is written at control instants only, or
    # not at the last step, starts as NaN.
    states = np.empty((n_states, n_steps))
    times, xs, x_dots, forces, x_d_dots, x_d_ddots = (np.empty(n_steps) for _ in range(6))
    x_ds, us, applied, surfaces, etas, imps = (np.full(n_steps, np.nan) for _ in range(6))
    first_command = plant.last_command
    data = plant.stepping_data()
    (stacked_free, stacked_contact), (count_free, count_contact) = (data.stacked,
                                                                    data.grid_counts)
    measure_rows = data.measure_rows
    levels_free, levels_contact = data.levels
    events_free, events_contact = data.event_stacks
    delay = int(plant_values['control.delay_steps'])
    lead = delay * _control_every(controller, step_ns)  # outputs apply this many steps later
    no_predictor = np.zeros((1, 1))
    form = _compiled_form(controller)
    checked = [stacked_free, stacked_contact, measure_rows]
    if form.kind is CompiledKind.SLIDING_MODE:
        checked.append(form.rows)
    if form.predictor is not None:
        checked.append(form.predictor)
    if data.wall_active:  # the contact-change search (compiled_events.event_step)
        checked.extend((levels_free[0], events_free, events_contact))
    causes = np.zeros(len(HAND_BACK_CAUSES) + 2, dtype=np.int64)
    dots = [form.rows[0]] if form.kind is CompiledKind.LQR_IMPEDANCE else []
    if not (blas_agrees(*checked) and dots_agree(*dots)):
        warnings.warn('the BLAS numba calls differs from the one of NumPy on this machine: '
                      'the fast engine is not bit-identical to the batch engine here',
                      RuntimeWarning)
    detection = scenario.contact_detection
    threshold = detection.force_threshold_n if detection is not None else math.inf
    debounce = detection.debounce_steps if detection is not None else 1
    scalars = np.array([first_command, 0.0, float(plant.regime), 0.0, 0.0, 0.0, 0.0])
    law_state = controller.law.running_state()
    # The last compiled law step: its index, then the running states it started from.
    # (one law for the whole run: its running states keep their size)
    last_in = np.full(_LAST_BEFORE + law_state.size, -1.0)
    w = plant.augmented_state
    events: list[dict] = []
    exit_code, reason = 0, f'duration {scenario.duration_s:g} s reached'
    fed = -1  # last step index the schedule has seen
    size = 0  # states recorded
    k = 0

    def sync_law():
        """Give the law the state the compiled steps left (as its own command would)."""
        j = int(last_in[_LAST_STEP])
        if j < 0:
            return  # no compiled control instant since the law was last resumed
        measurement = Measurement(
            float(states[0, j]), float(states[n_modes + 1, j]), states[1:n_modes + 1, j].copy(),
            states[n_modes + 2:, j].copy(), float(xs[j]), float(x_dots[j]), float(forces[j]))
        desired = Desired(float(x_ds[j]), float(x_d_dots[j]), float(x_d_ddots[j]))
        before = last_in[_LAST_BEFORE:_LAST_BEFORE + law_state.size].copy()
        outputs = (float(surfaces[j]), float(imps[j]), float(etas[j]))
        controller.law.resume(law_state.copy(), CompiledInstant(measurement, desired, before,
                                                                float(us[j]), outputs))
        last_in[_LAST_STEP] = -1.0

    def gate(candidate):
        """The plant's command gate: a finite command within the limit, else the held one."""
        if math.isfinite(candidate) and abs(candidate) <= max_abs:
            scalars[_VALID] = candidate
        else:
            scalars[_REFUSED] += 1.0
            scalars[_NON_FINITE] += not math.isfinite(candidate)

    def control(u):
        """Gate the command of this control instant (with the delay: the queued one)."""
        if not delay:
            gate(u)
            return
        if scalars[_HAS_QUEUED]:
            gate(float(scalars[_QUEUED]))
        scalars[_QUEUED], scalars[_HAS_QUEUED] = u, 1.0

    def plant_step(command):
        """One reference plant step from the compiled state; return False when it stopped."""
        nonlocal w, exit_code, reason
        plant.resume(w, Regime(int(scalars[_REGIME])), k, float(scalars[_VALID]))
        try:
            plant.step(command)
        except (PlantDiverged, ValueError) as error:
            exit_code, reason = 1, f'plant stopped: {error}'
            return False
        w = plant.augmented_state
        scalars[_REGIME] = float(plant.regime)
        return True

    def _step_to_control_instant(j):
        """After a switch refused at step j, as run_batch: the plant steps on with the
        command held to the next control instant and records its state; return the size."""
        nonlocal k
        every = _control_every(controller, step_ns)
        # With the delay the command computed at the last answered instant is still queued:
        # it applies at the next control instant, and the run ends at the one after.
        queued = bool(delay and scalars[_HAS_QUEUED])
        while True:
            applied[j] = scalars[_VALID]
            k = j
            if not plant_step(float(applied[j])):
                return j + 1
            j += 1
            x, x_dot, force, _, _ = plant.measurements()
            states[:, j] = plant.state
            times[j] = (j * step_ns) * 1e-9
            xs[j], x_dots[j], forces[j] = x, x_dot, force
            if schedule.finished(j):
                return j + 1
            if j % every == 0:
                if not queued:
                    return j + 1
                gate(float(scalars[_QUEUED]))
                queued = False

    starts_from_measurement = bool(controller.law_class.starts_from_measurement)
    while True:
        control_every = _control_every(controller, step_ns)
        form = _compiled_form(controller)
        if form.n_design > n_modes:  # pragma: no cover - the design check refuses this
            raise DesignError(f'design.modes = {form.n_design} exceeds plant.modes = '
                              f'{n_modes}')
        contact = schedule.phase is Phase.CONTACT
        trajectory = scenario.contact_desired if contact else scenario.free_desired
        if trajectory is None:  # pragma: no cover - the schema gives each phase a trajectory
            raise ValueError(f'{scenario.source}: no desired trajectory in this phase')
        desired = np.array([trajectory.start_m, trajectory.rate_m_per_s,
                            trajectory.position_m])
        detect = detection is not None and not contact
        fresh = starts_from_measurement and not controller.started
        k, why = _advance(
            k, n_steps, step_ns, duration_ns, control_every, bool(controller.pending), fresh, w,
            n_states, plant.state_bound, stacked_free, count_free, stacked_contact,
            count_contact, data.wall_active, measure_rows, int(form.kind), law_state,
            form.gains, form.rows, form.n_design, delay,
            form.predictor if form.predictor is not None else no_predictor, detect, threshold,
            float(debounce), trajectory.kind == TrajectoryKind.RAMP, desired, max_abs, scalars,
            last_in, states, times, xs, x_dots, forces, x_ds, x_d_dots, x_d_ddots, us, applied,
            surfaces, etas, imps, plant.step_s, levels_free, levels_contact, events_free,
            events_contact, data.fastest[FREE], data.fastest[CONTACT], data.level_scale,
            EVENT_LEVELS, EVENT_MIN_DWELL, EVENT_TOLERANCE, causes)
        if why == _END:
            size = min(k + 1, n_steps)
            break
        size = k + 1
        if why == _PLANT:
            if not plant_step(float(applied[k])):
                break
            k += 1
            continue
        # _FULL: the rest of step k through the reference objects, as run_batch does it.
        sync_law()
        force = float(forces[k])
        t_s = float(times[k])
        if schedule.finished(k):
            break
        # x_d of the phase decided from the states up to k - 1 (pipelined scenario).
        x_d, x_d_dot, x_d_ddot = schedule.desired(t_s)
        x_ds[k], x_d_dots[k], x_d_ddots[k] = x_d, x_d_dot, x_d_ddot
        if k % _control_every(controller, step_ns) == 0:
            q = states[1:n_modes + 1, k].copy()
            q_dot = states[n_modes + 2:, k].copy()
            # A law's fault gives NaN (ControllerCore.compute): refused by the gate.
            u = controller.compute(float(xs[k]), float(x_dots[k]), q, q_dot, force, x_d,
                                   x_d_dot, x_d_ddot, float(states[0, k]),
                                   float(states[n_modes + 1, k]))
            us[k] = u
            surfaces[k], imps[k], etas[k] = controller.last_outputs()
            control(u)
            law_state = controller.law.running_state()
        # The schedule sees step k after the controller answered it (a switch applies from
        # step k + 1).
        if detection is not None and schedule.phase is Phase.FREE:
            for j in range(max(fed + 1, k - debounce + 1), k):
                schedule.update(j, float(forces[j]))
        failed = apply_actions(schedule.update(k, force), controller, events)
        fed = k
        if failed is not None:
            exit_code, reason = 1, failed
            size = _step_to_control_instant(k)
            break
        applied[k] = scalars[_VALID]
        if not plant_step(float(applied[k])):
            break
        if detection is not None and schedule.phase is Phase.FREE:
            scalars[_COUNT] = float(_run_length(forces, k, threshold, debounce))
        k += 1

    if size < 2:
        raise PlantDiverged(f'the run ended after its first state: {reason}')
    # x_d is what the scenario publishes: at control instants only (desired_tip answers the
    # states the controller computes on).
    every = _control_every(controller, step_ns)
    if every > 1:
        x_ds[:size][np.arange(size) % every != 0] = math.nan

    def kept(values):
        """The first ``size`` values: a view of the whole run's buffer, a copy of the part of
        one that ended early (so the run does not hold the buffer of its full duration)."""
        return values[..., :size] if size == n_steps else values[..., :size].copy()
    z = kept(states).T  # (size, n_states) views, one state's series contiguous
    force_column = kept(forces)
    held = np.concatenate(([first_command], applied[:size - 1]))

    def at_application(values):
        """The controller's outputs at the step their command applies (lead steps later)."""
        if not lead:
            return kept(values)
        column = np.full(size, math.nan)
        column[lead:] = values[:max(size - lead, 0)]
        return column
    # The command gate's fault counts, named as the reference engine (and the plant) name them.
    non_finite = int(scalars[_NON_FINITE])
    faults = {fault.value: count for fault, count in (
        (CommandFault.LIMIT, int(scalars[_REFUSED]) - non_finite),
        (CommandFault.NON_FINITE, non_finite)) if count}
    run = RunData(
        t=kept(times), theta=z[:, 0], theta_dot=z[:, n_modes + 1], q=z[:, 1:n_modes + 1],
        q_dot=z[:, n_modes + 2:], x=kept(xs), x_dot=kept(x_dots), force=force_column,
        tau=np.asarray(plant.hub_torques(z, held, force_column)),
        u=at_application(us), x_d=kept(x_ds), s=at_application(surfaces),
        eta=at_application(etas), impedance_error=at_application(imps), events=events,
        metadata={'scenario': scenario, 'engine': 'fast', 'plant': plant_values,
                  'controller': controller_values, 'exit_code': exit_code,
                  'end_reason': reason, 'refused_commands': int(scalars[_REFUSED]),
                  'faults': faults,
                  'hand_backs': {name: int(causes[slot])
                                 for name, slot in HAND_BACK_CAUSES.items()},
                  'compiled_contact_changes': int(causes[_LOCATED]),
                  'compiled_event_steps': int(causes[_EVENT_STEPS])})
    return BatchResult(run, exit_code, reason, plant_values, controller_values, faults)
