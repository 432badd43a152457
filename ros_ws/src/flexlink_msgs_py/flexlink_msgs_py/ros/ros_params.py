"""Declare and validate ROS parameters from :class:`~flexlink_msgs_py.params.ParamSpec` tables.

Every flexlink node declares its parameters through :func:`declare_specs`, which builds a
``ParameterDescriptor`` (type, description with unit, range, read-only flag) for each spec, and
validates changes with :class:`ParameterGuard`, an on-set callback that starts from
``SetParametersResult(successful=True)`` and refuses a value with a reason naming the value and
the rule. The accepted values are applied by the node in its post-set callback or at its next
tick, never inside the on-set callback.
"""

import array
from typing import Any, Callable, Iterable, Mapping, Sequence, TYPE_CHECKING

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)

from flexlink_msgs_py.errors import one_line
from flexlink_msgs_py.params import ParameterError, ParamSpec, validate_value

if TYPE_CHECKING:
    from rclpy.node import Node
    from rclpy.parameter import Parameter

__all__ = ['declare_specs', 'ParameterGuard', 'STARTUP_ERRORS',
           'startup_refusal', 'check_startup_arguments']

_TYPES = {float: ParameterType.PARAMETER_DOUBLE, int: ParameterType.PARAMETER_INTEGER,
          bool: ParameterType.PARAMETER_BOOL, str: ParameterType.PARAMETER_STRING,
          list: ParameterType.PARAMETER_DOUBLE_ARRAY}


def _native_value(value: Any) -> Any:
    """Convert an rclpy parameter value to plain Python (arrays to lists of floats)."""
    if isinstance(value, (array.array, tuple)) or type(value).__name__ == 'ndarray':
        return [float(v) for v in value]
    return value


def _descriptor(spec: ParamSpec) -> ParameterDescriptor:
    descriptor = ParameterDescriptor(
        name=spec.name, type=_TYPES[spec.kind],
        description=spec.description + (
            f' [{spec.unit}]' if spec.unit and f'[{spec.unit}]' not in spec.description
            else ''),
        additional_constraints=spec.rule(), read_only=spec.read_only)
    if spec.kind is float and spec.low is not None and spec.high is not None:
        descriptor.floating_point_range = [FloatingPointRange(
            from_value=float(spec.low), to_value=float(spec.high), step=0.0)]
    elif spec.kind is int and spec.low is not None and spec.high is not None:
        descriptor.integer_range = [IntegerRange(from_value=int(spec.low),
                                                 to_value=int(spec.high), step=1)]
    return descriptor


def declare_specs(node: 'Node', specs: Iterable[ParamSpec]) -> dict[str, Any]:
    """Declare every spec on ``node`` and return the values it starts with.

    Values given on the command line or in a ``--params-file`` override the defaults; they
    are validated with the same rules as live changes and a bad one raises
    :class:`~flexlink_msgs_py.params.ParameterError` naming it.

    Returns
    -------
    dict
        name -> validated value.
    """
    values: dict[str, Any] = {}
    for spec in specs:
        if spec.kind is list and not spec.default:
            # ROS infers no type for an empty list, and get, dump and load need a value.
            raise TypeError(f'{spec.name}: a list parameter needs a non-empty default')
        parameter = node.declare_parameter(spec.name, spec.default, _descriptor(spec))
        values[spec.name] = validate_value(spec, _native_value(parameter.value))
    return values


class ParameterGuard:
    """On-set parameter callback that validates against specs.

    Parameters
    ----------
    specs : sequence of ParamSpec
        The node's parameters.
    check : callable, optional
        ``check(candidate_values: dict) -> None`` for rules across several parameters (for
        example, that a controller design exists); it raises ``ValueError`` with the reason.
    current : dict
        The node's current values; candidates are built on a copy of it.

    Notes
    -----
    Register with ``node.add_on_set_parameters_callback(guard)``. The guard only decides; the
    node applies accepted values itself (post-set callback or next tick).
    """

    def __init__(self, specs: Iterable[ParamSpec], current: Mapping[str, Any],
                 check: Callable[[dict[str, Any]], None] | None = None) -> None:
        self.specs = {spec.name: spec for spec in specs}
        self.current = current
        self.check = check
        self.last_refusal: str | None = None

    def candidate(self, parameters: Iterable['Parameter']) -> dict[str, Any]:
        """Validated copy of the current values with ``parameters`` applied."""
        values = dict(self.current)
        for parameter in parameters:
            spec = self.specs.get(parameter.name)
            if spec is None:
                continue  # not ours (for example use_sim_time)
            value = _native_value(parameter.value)
            if value is None:
                raise ParameterError(f'{parameter.name} refused: a value is required '
                                     f'({spec.rule()})')
            values[parameter.name] = validate_value(spec, value)
        return values

    def __call__(self, parameters: Sequence['Parameter']) -> SetParametersResult:
        result = SetParametersResult(successful=True)
        try:
            values = self.candidate(parameters)
            if self.check is not None:
                self.check(values)
        except (ValueError, TypeError) as error:
            result.successful = False
            result.reason = one_line(error)
            self.last_refusal = result.reason
        return result


def check_startup_arguments(node: 'Node', args: Sequence[str] | None = None) -> None:
    """Refuse the node's start-up arguments where the command line would refuse them.

    Call once the node has declared its parameters, before it starts working: every
    ``--params-file`` is read with the command line's rules and every parameter that applies
    to the node (file sections, ``-p``) must be one it declares
    (:func:`flexlink_msgs_py.paramfile.check_node_arguments`).

    Parameters
    ----------
    node : rclpy.node.Node
    args : list of str, optional
        The command line the node was started with (default ``sys.argv``).

    Raises
    ------
    flexlink_msgs_py.paramfile.ParameterFileError
        Naming the file, the section, the parameter and the nearest known name.
    """
    import sys
    from flexlink_msgs_py.paramfile import check_node_arguments
    check_node_arguments(sys.argv if args is None else args, node.get_fully_qualified_name(),
                         node.get_parameters_by_prefix(''))


def _startup_errors() -> tuple[type[Exception], ...]:
    from rclpy.exceptions import (InvalidParameterTypeException,
                                  InvalidParameterValueException)
    from rclpy.impl.implementation_singleton import rclpy_implementation
    return (ParameterError, InvalidParameterTypeException, InvalidParameterValueException,
            rclpy_implementation.RCLError, ValueError, TypeError)


#: What a node's start-up raises on refused parameters (file, ``-p`` or a broken YAML file).
STARTUP_ERRORS = _startup_errors()


def startup_refusal(node_name: str, error: BaseException, args: Sequence[str] | None = None
                    ) -> str:
    """One-line message for a start-up refusal, naming the parameter files given.

    Parameters
    ----------
    node_name : str
        The node's name, the message's prefix.
    error : Exception
        One of :data:`STARTUP_ERRORS`.
    args : list of str, optional
        The command line (default ``sys.argv``); ``--params-file`` arguments are named.
    """
    import sys
    args = list(sys.argv if args is None else args)
    files = [args[i + 1] for i, arg in enumerate(args[:-1]) if arg == '--params-file']
    text = one_line(error)
    if getattr(error, 'names_its_file', False):
        return f'{node_name}: {text}'  # a file of its own (a scenario): it names itself
    where = f' (parameter file {", ".join(files)})' if files else ''
    return f'{node_name}: initial parameters refused{where}: {text}'
