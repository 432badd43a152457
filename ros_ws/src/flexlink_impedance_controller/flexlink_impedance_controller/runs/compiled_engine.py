"""Compiled batch engine: the same steps as :func:`.batch.run_batch`, bit for bit (no rclpy).

The loop of :func:`.batch.run_batch` spends about 15 us per 1 ms step in Python calls around
a few hundred flops. This engine runs the ordinary steps in one numba-compiled function and
hands every other step back to the reference objects:

- **compiled** (``_advance``): the plant's measurement rows, the contact-force counting of the
  scenario's free phase, x_d(t), the sliding-mode law, the command gate, the plant step
  without a regime change and the plant step with contact changes (the plant's own event
  search, :mod:`.fast_events`). Each is the reference's own arithmetic in the reference's order:
  the matrix-vector products are ``np.dot`` on the plant's and the law's own stacked
  matrices, which numba sends to the same BLAS ``dgemv`` that NumPy's ``@`` uses; the scalar
  expressions are written term for term as in ``law.py`` and ``plant.py`` (numba keeps IEEE
  semantics: no fast-math, no contraction into fused multiply-adds).
- **reference** (``FlexiblePlant.step``, ``ControllerCore.compute``, ``ScenarioSchedule``):
  a step leaving ``state.max_abs`` or turning non-finite, a contact-change step whose search
  does not finish in the compiled copy (more than 64 changes, no convergence: never seen), the
  step where contact detection completes (gains validated and staged, design swapped with
  bumpless transfer, x_d switched), a non-finite command, and a control step with a staged
  design. ``run.metadata['hand_backs']`` counts these steps by cause,
  ``run.metadata['compiled_contact_changes']`` the contact changes located compiled.

NumPy and SciPy ship their own OpenBLAS builds (here 0.3.31 and 0.3.30); that they agree bit
for bit on these products is checked once per process and matrix shape
(:func:`blas_agrees`; a warning when they do not, and the results then differ from the
reference in the last bits of a product). The results are therefore bit-identical to the
reference engine: ``tests/unit/flexlink_impedance_controller/runs/test_compiled_engine.py`` checks every array of case (a), of runs with many
contact events, and of case (c) K = 8 over its divergence with command-gate hits (against
``run_batch`` up to the first refused command, against a plain gated loop over the reference
objects throughout). Fusing plant and controller into one matrix per step
would change the summation order and is not done: see ``bench/README.md`` for its measured
floor.

Semantics this engine follows (the reference engine is getting them too):

- **command gate**: a non-finite command, or ``|u| > command.max_abs``, is refused and the last
  valid command (initially the plant's 0.0) is held for that step; refusals are counted in
  ``run.metadata['refused_commands']``. ``run.u`` is the command the controller computed (as
  the ``command`` topic carries it), the hub torque ``run.tau`` uses the command applied.
- **sampling**: the controller computes only at plant steps whose time is a whole multiple of
  ``control.period`` (a whole multiple of ``plant.step``); in between the plant holds the last
  applied command and ``u``, ``s``, ``eta``, ``impedance_error`` are NaN at those steps.
- a command the law cannot compute (``SlidingModeLaw.compute`` raises on a non-finite u) is
  refused like a non-finite one; the law's states are then left as they were.
- **command delay** (``control.delay_steps = 1``, as :func:`.batch.run_batch`): the law runs
  on its one-step prediction (``SlidingModeLaw._predicted``, written term for term, the
  product on the law's own predictor matrix), the command computed at one control instant is
  gated and applied at the next (the first instant applies the held command), the
  controller's outputs ``u``, ``s``, ``eta``, ``impedance_error`` are shown at the step their
  command applies, and a refused switch ends the run one control instant later.

Private attributes read or written here (the reference objects own the state between
compiled stretches): ``FlexiblePlant._w``, ``._regime``, ``._stacked``, ``._measure_rows``,
``._wall_active``; ``SlidingModeLaw._rows``, ``._CBf``, ``._C3``, ``._k``, ``._phi``,
``._alpha``, ``._beta``, ``._cb``, ``._B2``, ``._Bf2``, ``._M``, ``._D``, ``._K``,
``._period``, ``._n``, ``._eta``, ``._sigma``, ``._last``, ``._last_inputs``,
``._predictor``, ``._previous_u``, ``._z``, ``._predicted``.
"""

import copy
from dataclasses import dataclass
import math
import sys
from typing import Callable, Sequence
import warnings

from flexlink_msgs_py.lockstep import CommandFault
from flexlink_plant.contact import CONTACT, FREE
from flexlink_plant.plant import (
    EVENT_LEVELS, EVENT_MIN_DWELL, EVENT_TOLERANCE, FlexiblePlant, PlantDiverged,
    plant_from_values)
import numpy as np
from numba import njit

from flexlink_impedance_controller.runs.data import RunData
from flexlink_impedance_controller.runs.reference_engine import (
    apply_actions, BatchResult, run_resolved)
from flexlink_impedance_controller.runs.blas_check import blas_agrees
from flexlink_impedance_controller.runs.compiled_events import EVENT_DONE, event_step
from flexlink_impedance_controller.design.errors import DesignError
from flexlink_impedance_controller.control.law_interface import DEFAULT_LAW
from flexlink_impedance_controller.runs.parameters import resolve_run, RunParameters
from flexlink_impedance_controller.control.core import ControllerCore
from flexlink_impedance_controller.scenario.schema import Scenario, TrajectoryKind
from flexlink_impedance_controller.scenario.schedule import ScenarioSchedule
from flexlink_impedance_controller.scenario.schedule import Phase

__all__ = ['RunSetup', 'build_run', 'build_resolved', 'run_fast', 'run_fast_resolved',
           'run_setup', 'blas_agrees', 'needs_compiling', 'warm_up']


# Why _advance returned.
_END, _FULL, _PLANT = 0, 1, 2
# Counters of _advance (``causes``): the steps handed back to the reference objects by cause,
# and the contact changes the compiled search located.
(_BY_DETECTION, _BY_STAGED, _BY_NON_FINITE, _BY_BOUND, _BY_CONTACT, _LOCATED,
 _EVENT_STEPS) = range(7)
#: Names of the hand-back causes in ``run.metadata['hand_backs']``.
HAND_BACK_CAUSES = {'detection': _BY_DETECTION, 'staged_design': _BY_STAGED,
                    'non_finite_command': _BY_NON_FINITE, 'plant_bound': _BY_BOUND,
                    'contact_change': _BY_CONTACT}
# Slots of the scalar state vector shared with _advance. With control.delay_steps = 1:
# _PREVIOUS is the law's previous command (what its predictor holds), _QUEUED the command
# computed at the last control instant, to be gated and applied at the next, and _HAS_QUEUED
# 0 until the first one is computed (the first instant applies the held command).
# _NON_FINITE counts the refusals (of the _REFUSED ones) of a non-finite command.
(_ETA, _SIGMA, _VALID, _COUNT, _REGIME, _REFUSED, _PREVIOUS, _QUEUED, _HAS_QUEUED,
 _NON_FINITE) = range(10)
# Slots of the law's scalar parameters.
(_CBF, _C3, _KGAIN, _PHI, _ALPHA, _BETA, _CB, _B2, _BF2, _M, _D, _KIMP,
 _PERIOD) = range(13)


@njit(cache=True)
def _advance(k, n_steps, step_ns, duration_ns, control_every, pending, w, n_states, bound,
             stacked_free, count_free, stacked_contact, count_contact, wall_active,
             measure_rows, rows, n_design, law, delay, predict, detect, threshold, debounce,
             ramp, desired, max_abs, scalars, last_in, states, times, xs, x_dots, forces, x_ds,
             x_d_dots, x_d_ddots, us, applied, surfaces, etas, imps, step_s, levels_free,
             levels_contact, events_free, events_contact, fastest_free, fastest_contact,
             level_scale, n_levels, min_dwell, tolerance, causes):
    """Run steps k, k + 1, ... until one needs the reference objects; return (k, why).

    A step with contact changes runs :func:`.fast_events.event_step` (the plant's own search);
    ``causes`` counts the steps handed back by cause and the contact changes located.
    """
    size = n_states + 2
    n = (n_states - 2) // 2
    z = np.empty(2 * n_design + 3)
    # The predictor's input [m, u_{k-1}, f, x_d''] and output m (delay 1).
    m_size = 2 * n_design + 2
    predictor_in = np.empty(m_size + 3)
    predicted = np.empty(m_size)
    # Outputs of the products (np.dot with out: the same BLAS call, no allocation).
    measured = np.empty(3)
    product = np.empty(3)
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
            states[k, i] = w[i]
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
        # 4. The law (SlidingModeLaw.compute) at control steps, then the command gate.
        if k % control_every == 0:
            if pending:
                causes[_BY_STAGED] += 1
                return k, _FULL
            eta, sigma = scalars[_ETA], scalars[_SIGMA]
            z[0] = eta
            z[1] = x - x_d
            z[2] = x_dot - x_d_dot
            for i in range(n_design):
                z[3 + 2 * i] = w[1 + i]
                z[4 + 2 * i] = w[n + 2 + i]
            x_law, x_dot_law = x, x_dot
            if delay:
                # SlidingModeLaw._predicted: m one period ahead, the reference extrapolated.
                for i in range(m_size):
                    predictor_in[i] = z[1 + i]
                predictor_in[m_size] = scalars[_PREVIOUS]
                predictor_in[m_size + 1] = force
                predictor_in[m_size + 2] = x_d_ddot
                np.dot(predict, predictor_in, predicted)
                for i in range(m_size):
                    z[1 + i] = predicted[i]
                period = law[_PERIOD]
                x_d = x_d + period * x_d_dot + 0.5 * period * period * x_d_ddot
                x_d_dot = x_d_dot + period * x_d_ddot
                x_law, x_dot_law = x_d + z[1], x_d_dot + z[2]
            np.dot(rows, z, product)
            s, c_a_z, a2_z = product[0], product[1], product[2]
            v = s / law[_PHI]
            low = v if v < 1.0 else 1.0
            sat = low if low > -1.0 else -1.0
            u = -(c_a_z + law[_CBF] * force - law[_C3] * x_d_ddot + law[_KGAIN] * sat
                  + law[_ALPHA] * s + law[_BETA] * sigma) / law[_CB]
            if not math.isfinite(u):
                causes[_BY_NON_FINITE] += 1
                return k, _FULL
            e, e_dot = x_law - x_d, x_dot_law - x_d_dot
            e_ddot = (a2_z + law[_B2] * u + law[_BF2] * force) - x_d_ddot
            us[k] = u
            surfaces[k] = s
            etas[k] = eta
            imps[k] = law[_M] * e_ddot + law[_D] * e_dot + law[_KIMP] * e + force
            scalars[_ETA] = eta + law[_PERIOD] * (law[_KIMP] * e + force)
            scalars[_SIGMA] = sigma + law[_PERIOD] * s
            last_in[0] = k
            last_in[1] = sigma
            last_in[2] = scalars[_PREVIOUS]
            scalars[_PREVIOUS] = u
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
    # _advance's cache holds the contact-change step it calls (compiled_events.event_step).
    from flexlink_impedance_controller.runs.blas_check import _compiled_products
    return (_advance, _compiled_products)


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
    # The argument types of run_setup's call (one signature: a second would compile again).
    cube = np.zeros((1, 1, 1))
    _advance(0, 0, 1, 0, 1, False, one, 0, 1.0, square, 0, square, 0, False, square, square,
             0, one, 0, square, False, 0.0, 1.0, False, one, 1.0, one, one, square, empty,
             empty, empty, empty, empty, empty, empty, empty, empty, empty, empty, empty,
             1.0, cube, cube, square, square, 1.0, 1.0, 1.0, 0, 0.0, 0.0,
             np.zeros(len(HAND_BACK_CAUSES) + 2, dtype=np.int64))
    _kernels()[1](square, square)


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
    array for array (the same computation, done once), in its initial state.
    """
    key = repr(sorted(plant_values.items()))
    prototype = _PLANTS.get(key)
    if prototype is None:
        prototype = plant_from_values(plant_values)
        if len(_PLANTS) >= PLANT_LIMIT:
            _PLANTS.clear()
        _PLANTS[key] = prototype
    return copy.deepcopy(prototype)


@dataclass
class RunSetup:
    """Everything one run needs, built as :func:`.batch.run_batch` builds it.

    Attributes
    ----------
    scenario : Scenario
        The effective scenario (``--set`` plant overrides and ``--duration`` applied).
    plant_values, controller_values : dict
        Resolved parameters.
    plant : FlexiblePlant
    controller : ControllerCore
    schedule : ScenarioSchedule
    """

    scenario: Scenario
    plant_values: dict
    controller_values: dict
    plant: FlexiblePlant
    controller: ControllerCore
    schedule: ScenarioSchedule


def build_run(scenario: Scenario, sets: Sequence[str] = (), duration: float | None = None,
              params_file: str | None = None, reuse_designs: bool = False) -> RunSetup:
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
    RunSetup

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
    return build_resolved(parameters, reuse_designs)


def build_resolved(parameters: RunParameters, reuse_designs: bool = False) -> RunSetup:
    """Plant, controller and schedule of resolved parameters, as :func:`.batch.run_resolved`.

    Parameters
    ----------
    parameters : RunParameters
        From :func:`~flexlink_impedance_controller.runs.parameters.resolve_run`.
    reuse_designs : bool
        See :func:`build_run`.

    Returns
    -------
    RunSetup
    """
    if not isinstance(parameters, RunParameters):
        raise TypeError(f'parameters must be RunParameters, found '
                        f'{type(parameters).__name__}')
    scenario = parameters.scenario
    plant_values, controller_values = parameters.plant, parameters.controller
    plant = _reused_plant(plant_values) if reuse_designs else plant_from_values(plant_values)
    try:
        controller = _ReusingCore(controller_values) if reuse_designs else \
            ControllerCore(controller_values, parameters.checked)
    except DesignError as error:
        raise DesignError(f'{scenario.source}: free-phase gains refused: {error}') from None
    schedule = ScenarioSchedule(scenario, plant.step_ns)
    return RunSetup(scenario, plant_values, controller_values, plant, controller, schedule)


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
        As :func:`run_fast`; a law other than ``sliding_mode`` runs on
        :func:`.batch.run_resolved` (said once per law and process, on stderr).
    """
    name = parameters.controller.get('controller.law', DEFAULT_LAW)
    if name == DEFAULT_LAW:
        return run_setup(build_resolved(parameters, reuse_designs=reuse_designs))
    if name not in _FALLBACK_SAID:
        _FALLBACK_SAID.add(name)
        print(f'controller.law = {name}: the compiled engine runs only {DEFAULT_LAW}; running '
              'the reference engine', file=sys.stderr, flush=True)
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


def _law_scalars(law):
    return np.array([law._CBf, law._C3, law._k, law._phi, law._alpha, law._beta, law._cb,
                     law._B2, law._Bf2, law._M, law._D, law._K, law._period])


def _run_length(forces, k, threshold, limit):
    """Consecutive steps up to k (at most ``limit``) whose force counts for detection."""
    count = 0
    while count < limit and k - count >= 0 and forces[k - count] > threshold:
        count += 1
    return count


def run_fast(scenario: Scenario, sets: Sequence[str] = (), duration: float | None = None,
             params_file: str | None = None, *, reuse_designs: bool = False) -> BatchResult:
    """Run ``scenario`` with the compiled engine; same result as :func:`.batch.run_batch`.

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
    """:func:`run_fast` of resolved parameters: the compiled twin of :func:`.batch.run_resolved`.

    Parameters
    ----------
    parameters : RunParameters
        From :func:`~flexlink_impedance_controller.runs.parameters.resolve_run` (with its design
        check: the engine starts from the checked design, as the reference does).

    Returns
    -------
    BatchResult
    """
    return run_setup(build_resolved(parameters))


def run_setup(setup):
    """Run a :class:`RunSetup` (:func:`build_run`, :func:`build_resolved`) to its end.

    Returns
    -------
    BatchResult
        As :func:`run_fast`.
    """
    scenario, plant, controller, schedule = (setup.scenario, setup.plant, setup.controller,
                                             setup.schedule)
    plant_values, controller_values = setup.plant_values, setup.controller_values
    max_abs = float(plant_values['command.max_abs'])
    step_ns = plant.step_ns
    n_states = plant.n_states
    n_modes = plant.model.n_modes
    duration_ns = int(round(scenario.duration_s * 1e9))
    n_steps = duration_ns // step_ns + 1
    states = np.full((n_steps, n_states), np.nan)
    times, xs, x_dots, forces = (np.full(n_steps, np.nan) for _ in range(4))
    x_ds, x_d_dots, x_d_ddots, us, applied, surfaces, etas, imps = (
        np.full(n_steps, np.nan) for _ in range(8))
    first_command = plant.last_command
    stacked_free, count_free = plant._stacked[0]
    stacked_contact, count_contact = plant._stacked[1]
    stacked_free = np.ascontiguousarray(stacked_free)
    stacked_contact = np.ascontiguousarray(stacked_contact)
    measure_rows = np.ascontiguousarray(plant._measure_rows)
    delay = int(plant_values['control.delay_steps'])
    lead = delay * _control_every(controller, step_ns)  # outputs apply this many steps later
    no_predictor = np.zeros((1, 1))
    checked = [stacked_free, stacked_contact, measure_rows,
               np.ascontiguousarray(controller.law._rows)]
    if delay:
        checked.append(controller.law._predictor.matrix)
    # The plant's contact-change search (fast_events.event_step): its levels and event rows.
    aug = n_states + 2
    if plant._wall_active:
        levels_free, levels_contact = plant.levels(FREE), plant.levels(CONTACT)
        checked.extend((levels_free[0], plant._event_stack[FREE], plant._event_stack[CONTACT]))
    else:
        levels_free = levels_contact = np.zeros((1, aug, aug))
    events_free = plant._event_stack[FREE]
    events_contact = plant._event_stack[CONTACT]
    causes = np.zeros(len(HAND_BACK_CAUSES) + 2, dtype=np.int64)
    if not blas_agrees(*checked):
        warnings.warn('the BLAS numba calls differs from the one of NumPy on this machine: '
                      'the fast engine is not bit-identical to the batch engine here',
                      RuntimeWarning)
    detection = scenario.contact_detection
    threshold = detection.force_threshold_n if detection is not None else math.inf
    debounce = detection.debounce_steps if detection is not None else 1
    scalars = np.array([controller.law._eta, controller.law._sigma, first_command, 0.0,
                        float(plant._regime), 0.0, controller.law._previous_u, 0.0, 0.0, 0.0])
    # The last compiled law step: its index, the sigma and the previous command it used.
    last_in = np.array([-1.0, 0.0, 0.0])
    w = plant._w.copy()
    events = []
    exit_code, reason = 0, f'duration {scenario.duration_s:g} s reached'
    fed = -1  # last step index the schedule has seen
    size = 0  # states recorded
    k = 0

    def sync_law():
        """Give the law the state the compiled steps left (as its own compute would)."""
        law = controller.law
        law._eta, law._sigma = float(scalars[_ETA]), float(scalars[_SIGMA])
        j = int(last_in[0])
        if j >= 0:
            q = states[j, 1:n_modes + 1].copy()
            q_dot = states[j, n_modes + 2:].copy()
            x, x_dot, force = float(xs[j]), float(x_dots[j]), float(forces[j])
            x_d, x_d_dot, x_d_ddot = float(x_ds[j]), float(x_d_dots[j]), float(x_d_ddots[j])
            if delay:
                # What the law ran on: its own prediction, with the command it then held.
                law._previous_u = float(last_in[2])
                z = law._z(float(etas[j]), x, x_dot, q, q_dot, x_d, x_d_dot, law._n)
                x, x_dot, q, q_dot, x_d, x_d_dot = law._predicted(z, q, q_dot, force, x_d,
                                                                  x_d_dot, x_d_ddot)
            law._last_inputs = (x, x_dot, q, q_dot, force, x_d, x_d_dot, x_d_ddot)
            law._last = (float(surfaces[j]), float(imps[j]), float(etas[j]), float(us[j]),
                         x - x_d, x_d, float(last_in[1]))
            last_in[0] = -1.0
        law._previous_u = float(scalars[_PREVIOUS])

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
        plant._w = w.copy()
        plant._regime = int(scalars[_REGIME])
        plant.step_index = k
        plant.last_command = float(scalars[_VALID])
        try:
            plant.step(command)
        except (PlantDiverged, ValueError) as error:
            exit_code, reason = 1, f'plant stopped: {error}'
            return False
        w = np.ascontiguousarray(plant._w, dtype=float).copy()
        scalars[_REGIME] = float(plant._regime)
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
            states[j] = plant.state
            times[j] = (j * step_ns) * 1e-9
            xs[j], x_dots[j], forces[j] = x, x_dot, force
            if schedule.finished(j):
                return j + 1
            if j % every == 0:
                if not queued:
                    return j + 1
                gate(float(scalars[_QUEUED]))
                queued = False

    while True:
        control_every = _control_every(controller, step_ns)
        law = controller.law
        if law._n > n_modes:  # pragma: no cover - the design check refuses this
            raise DesignError(f'design.modes = {law._n} exceeds plant.modes = {n_modes}')
        contact = schedule.phase is Phase.CONTACT
        trajectory = scenario.contact_desired if contact else scenario.free_desired
        desired = np.array([trajectory.start_m, trajectory.rate_m_per_s,
                            trajectory.position_m])
        detect = detection is not None and not contact
        k, why = _advance(
            k, n_steps, step_ns, duration_ns, control_every, bool(controller.pending), w, n_states,
            plant.state_bound, stacked_free, count_free, stacked_contact, count_contact,
            plant._wall_active, measure_rows, np.ascontiguousarray(law._rows), law._n,
            _law_scalars(law), delay, law._predictor.matrix if delay else no_predictor, detect,
            threshold, float(debounce),
            trajectory.kind == TrajectoryKind.RAMP, desired, max_abs, scalars, last_in, states,
            times, xs, x_dots, forces, x_ds, x_d_dots, x_d_ddots, us, applied, surfaces, etas,
            imps, plant.step_s, levels_free, levels_contact, events_free, events_contact,
            plant._fastest[FREE], plant._fastest[CONTACT], plant._level_scale, EVENT_LEVELS,
            EVENT_MIN_DWELL, EVENT_TOLERANCE, causes)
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
            q = states[k, 1:n_modes + 1].copy()
            q_dot = states[k, n_modes + 2:].copy()
            try:
                u = controller.compute(float(xs[k]), float(x_dots[k]), q, q_dot, force, x_d,
                                       x_d_dot, x_d_ddot)
            except ValueError:  # a non-finite command: refused, the law's state unchanged
                us[k] = math.nan
                control(math.nan)
            else:
                us[k] = u
                surfaces[k], imps[k], etas[k] = controller.last_outputs()
                control(u)
            scalars[_ETA], scalars[_SIGMA] = controller.law._eta, controller.law._sigma
            scalars[_PREVIOUS] = controller.law._previous_u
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
    x_ds[:size][np.arange(size) % _control_every(controller, step_ns) != 0] = math.nan
    z = states[:size]
    force = forces[:size].copy()
    held = np.concatenate(([first_command], applied[:size - 1]))

    def at_application(values):
        """The controller's outputs at the step their command applies (lead steps later)."""
        if not lead:
            return values[:size].copy()
        column = np.full(size, math.nan)
        column[lead:] = values[:max(size - lead, 0)]
        return column
    # The command gate's fault counts, named as the reference engine (and the plant) name them.
    non_finite = int(scalars[_NON_FINITE])
    faults = {fault.value: count for fault, count in (
        (CommandFault.LIMIT, int(scalars[_REFUSED]) - non_finite),
        (CommandFault.NON_FINITE, non_finite)) if count}
    run = RunData(
        t=times[:size].copy(), theta=z[:, 0].copy(), theta_dot=z[:, n_modes + 1].copy(),
        q=z[:, 1:n_modes + 1].copy(), q_dot=z[:, n_modes + 2:].copy(), x=xs[:size].copy(),
        x_dot=x_dots[:size].copy(), force=force, tau=plant.hub_torques(z, held, force),
        u=at_application(us), x_d=x_ds[:size].copy(), s=at_application(surfaces),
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
