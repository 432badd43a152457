"""The two batch engines and the choice between them (no rclpy).

``flexlink batch`` runs the compiled engine (:mod:`.compiled_engine`, bit-identical to the
reference) by default and the reference loop (:func:`.reference_engine.run_resolved`) where the
compiled one does not cover a run: :func:`compiled_unsupported` is the one place that says
where (each reason a line of its own; a new one joins there), :func:`choose_engine` the one
place that chooses.

The module itself imports neither NumPy nor the engines: :class:`Engine` names the choices of
the ``flexlink`` parser (``--engine``), which is built without the numerical modules; each
function imports what it runs.
"""

from dataclasses import dataclass
from enum import Enum
from typing import Callable, Optional, TYPE_CHECKING

if TYPE_CHECKING:
    from flexlink_impedance_controller.runs.reference_engine import BatchResult
    from flexlink_impedance_controller.runs.parameters import RunParameters

__all__ = ['Engine', 'EngineRun', 'compiled_unsupported', 'choose_engine', 'run_engine',
           'prepare_compiled', 'law_not_compiled']


class Engine(str, Enum):
    """A batch engine (``flexlink batch --engine``)."""

    #: :mod:`.compiled_engine`: the ordinary steps in one compiled function, bit-identical.
    COMPILED = 'compiled'
    #: :func:`.reference_engine.run_resolved`: the node graph's loop in Python.
    REFERENCE = 'reference'


@dataclass
class EngineRun:
    """A run and the engine that made it.

    Attributes
    ----------
    result : BatchResult
    engine : Engine
        The engine that ran.
    fallback : str or None
        Why the reference engine ran when the compiled one was asked for, else None.
    """

    result: 'BatchResult'
    engine: Engine
    fallback: Optional[str] = None


def law_not_compiled(name: str) -> Optional[str]:
    """Why the compiled engine has no copy of ``controller.law = name``, or None.

    It has one of each built-in law (:mod:`.compiled_laws`), of no other.
    """
    from flexlink_impedance_controller.control.law_interface import BUILT_IN_LAWS
    if name in BUILT_IN_LAWS:
        return None
    return (f'controller.law = {name}: the compiled engine runs only the built-in laws '
            f'({", ".join(BUILT_IN_LAWS)})')


def _blas_reason(parameters) -> Optional[str]:
    """Why numba's products would not be NumPy's on this machine for this run, or None."""
    import numpy as np
    from flexlink_plant.plant import plant_from_values
    from flexlink_impedance_controller.control.law_interface import DEFAULT_LAW
    from flexlink_impedance_controller.runs.blas_check import blas_agrees, dots_agree

    plant = plant_from_values(parameters.plant)
    law = parameters.controller.get('controller.law', DEFAULT_LAW)
    if law == DEFAULT_LAW:
        n_design = int(parameters.controller['design.modes'])
        size = 2 * n_design + 2  # the law's design state without eta (its predictor's output)
        shapes = [(3, size + 1)]
        if parameters.plant['control.delay_steps']:
            shapes.append((size, size + 3))
    else:
        shapes = []
    rng = np.random.default_rng(0)
    data = plant.stepping_data()
    matrices = [*data.stacked, data.measure_rows]
    matrices += [rng.standard_normal(shape) for shape in shapes]
    # The LQR law's K_p @ error: a product of two vectors (ddot).
    rows = [rng.standard_normal(plant.n_states)] if law == 'lqr_impedance' else []
    if blas_agrees(*matrices) and dots_agree(*rows):
        return None
    return ("numba's BLAS products differ from NumPy's on this machine (the compiled engine "
            'would not be bit-identical)')


def compiled_unsupported(parameters: 'RunParameters') -> Optional[str]:
    """Why the compiled engine cannot run ``parameters`` bit-identically, or None.

    Parameters
    ----------
    parameters : RunParameters
        The resolved run (:func:`~flexlink_impedance_controller.runs.parameters.resolve_run`).

    Returns
    -------
    str or None
        One line, for the user: the reason the reference engine runs instead.
    """
    from flexlink_impedance_controller.control.law_interface import DEFAULT_LAW
    from flexlink_impedance_controller.runs.parameters import RunParameters
    if not isinstance(parameters, RunParameters):
        raise TypeError(f'parameters must be RunParameters, found '
                        f'{type(parameters).__name__}')
    reason = law_not_compiled(parameters.controller.get('controller.law', DEFAULT_LAW))
    if reason is not None:
        return reason
    try:
        import numba  # noqa: F401
    except ImportError as error:
        return f'numba cannot be imported ({error})'
    return _blas_reason(parameters)


def prepare_compiled(notice: Optional[Callable[[str], None]] = None) -> None:
    """Compile (once per environment) or load the compiled engine into this process.

    ``notice(text)`` gets one progress line first when it has to be compiled
    (:func:`.compiled_engine.warm_up`).
    """
    from flexlink_impedance_controller.runs.compiled_engine import warm_up
    warm_up(notice)


def choose_engine(parameters: 'RunParameters', engine: 'Engine | str' = Engine.COMPILED,
                  notice: Callable[[str], None] | None = None
                  ) -> tuple['Engine', Optional[str]]:
    """The engine that runs ``parameters`` when ``engine`` is asked for, made ready.

    Parameters
    ----------
    parameters : RunParameters
    engine : Engine or str
        The engine asked for.
    notice : callable, optional
        ``notice(text)``: one line when the reference runs instead of the compiled engine
        (and why), one when the compiled engine has to be compiled first.

    Returns
    -------
    (Engine, str or None)
        The engine, and why the reference runs where the compiled engine was asked for.
    """
    engine = Engine(engine)
    if engine is Engine.REFERENCE:
        return engine, None
    reason = compiled_unsupported(parameters)
    if reason is not None:
        if notice is not None:
            notice(f'{parameters.scenario.name}: the reference engine runs it: {reason}')
        return Engine.REFERENCE, reason
    prepare_compiled(notice)
    return Engine.COMPILED, None


def run_engine(parameters: 'RunParameters', engine: 'Engine | str' = Engine.COMPILED,
               fallback: Optional[str] = None) -> EngineRun:
    """Run resolved parameters on ``engine`` (chosen by :func:`choose_engine`).

    Parameters
    ----------
    parameters : RunParameters
    engine : Engine or str
    fallback : str, optional
        Why the reference runs (from :func:`choose_engine`), kept in the result.

    Returns
    -------
    EngineRun
    """
    engine = Engine(engine)
    if engine is Engine.COMPILED:
        from flexlink_impedance_controller.runs.compiled_engine import run_fast_resolved
        return EngineRun(run_fast_resolved(parameters), engine)
    from flexlink_impedance_controller.runs.reference_engine import run_resolved
    return EngineRun(run_resolved(parameters), engine, fallback)
