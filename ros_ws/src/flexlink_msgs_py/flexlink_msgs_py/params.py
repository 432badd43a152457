"""Parameter specifications shared by nodes and command-line tools (no rclpy).

A :class:`ParamSpec` says a parameter's name, type, default, unit, range and whether it may
change while a node runs. Nodes turn specs into ROS parameter declarations (see
:mod:`flexlink_msgs_py.ros_params`); command-line tools use the same specs to validate
``--set name=value`` overrides and ROS parameter files, so a value is judged by one rule
everywhere.
"""

from dataclasses import dataclass
import math
from pathlib import Path

import yaml

__all__ = ['ParamSpec', 'ParameterError', 'validate_value', 'parse_set_option',
           'load_params_file', 'resolve_parameters']


class ParameterError(ValueError):
    """A parameter value, file or override breaks its rule."""


@dataclass(frozen=True)
class ParamSpec:
    """Specification of one parameter.

    Attributes
    ----------
    name : str
        Dotted ROS parameter name, for example ``beam.length``.
    kind : type
        ``float``, ``int``, ``bool``, ``str`` or ``list`` (a list of floats).
    default : object
        Default value.
    description : str
        What it is, with its unit.
    unit : str
        Unit, ``''`` for dimensionless.
    low, high : float or None
        Inclusive bounds (for floats and ints; for lists, bounds of every element).
    low_open, high_open : bool
        Make the corresponding bound exclusive.
    choices : tuple of str
        Allowed strings (``str`` parameters).
    read_only : bool
        True when changing it on a running node makes no sense.
    """

    name: str
    kind: type
    default: object
    description: str
    unit: str = ''
    low: float = None
    high: float = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple = ()
    read_only: bool = False

    def rule(self):
        """Human-readable rule, used in refusal messages."""
        parts = [self.kind.__name__ if self.kind is not list else 'list of floats']
        if self.low is not None or self.high is not None:
            lo = '(' if self.low_open else '['
            hi = ')' if self.high_open else ']'
            low = '-inf' if self.low is None else f'{self.low:g}'
            high = 'inf' if self.high is None else f'{self.high:g}'
            parts.append(f'in {lo}{low}, {high}{hi}')
        if self.choices:
            parts.append('one of ' + ', '.join(repr(c) for c in self.choices))
        return ' '.join(parts)


def _check_number(spec, value, label):
    if not math.isfinite(value):
        raise ParameterError(f'{label} = {value!r} refused: must be finite ({spec.rule()})')
    if spec.low is not None and (value < spec.low or (spec.low_open and value == spec.low)):
        raise ParameterError(f'{label} = {value!r} refused: must be {spec.rule()}')
    if spec.high is not None and (value > spec.high or (spec.high_open and value == spec.high)):
        raise ParameterError(f'{label} = {value!r} refused: must be {spec.rule()}')


def validate_value(spec, value):
    """Check ``value`` against ``spec`` and return it converted to the spec's type.

    Integers are accepted for float parameters; nothing else is converted.

    Raises
    ------
    ParameterError
        With the parameter's name, the value and the rule it breaks.
    """
    label = spec.name
    if spec.kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(f'{label} = {value!r} refused: must be a float '
                                 f'({spec.rule()}), found {type(value).__name__}')
        value = float(value)
        _check_number(spec, value, label)
    elif spec.kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParameterError(f'{label} = {value!r} refused: must be an integer '
                                 f'({spec.rule()}), found {type(value).__name__}')
        _check_number(spec, value, label)
    elif spec.kind is bool:
        if not isinstance(value, bool):
            raise ParameterError(f'{label} = {value!r} refused: must be a bool, found '
                                 f'{type(value).__name__}')
    elif spec.kind is str:
        if not isinstance(value, str):
            raise ParameterError(f'{label} = {value!r} refused: must be a string, found '
                                 f'{type(value).__name__}')
        if spec.choices and value not in spec.choices:
            raise ParameterError(f'{label} = {value!r} refused: must be {spec.rule()}')
    elif spec.kind is list:
        if not isinstance(value, (list, tuple)):
            raise ParameterError(f'{label} = {value!r} refused: must be a list of floats, '
                                 f'found {type(value).__name__}')
        converted = []
        for i, item in enumerate(value):
            if isinstance(item, bool) or not isinstance(item, (int, float)):
                raise ParameterError(f'{label}[{i}] = {item!r} refused: must be a float')
            _check_number(spec, float(item), f'{label}[{i}]')
            converted.append(float(item))
        value = converted
    else:  # pragma: no cover - a programming error in a spec table
        raise TypeError(f'unsupported parameter kind {spec.kind!r} for {label}')
    return value


def parse_set_option(text, specs):
    """Parse one ``--set name=value`` override.

    The value is read as YAML (``1e-3``, ``true``, ``[1, 2]``, ``lockstep``) and validated
    against the spec of ``name``.

    Returns
    -------
    (str, object)
        The name and the validated value.
    """
    if '=' not in text:
        raise ParameterError(f'--set {text!r}: expected name=value')
    name, _, raw = text.partition('=')
    name = name.strip()
    by_name = {s.name: s for s in specs}
    if name not in by_name:
        raise ParameterError(f'--set {text!r}: unknown parameter {name!r}; known: '
                             + ', '.join(sorted(by_name)))
    try:
        value = yaml.safe_load(raw)
    except yaml.YAMLError as error:
        raise ParameterError(f'--set {text!r}: value is not valid YAML ({error})') from None
    if by_name[name].kind is str and not isinstance(value, str):
        value = raw.strip()
    if by_name[name].kind is float and isinstance(value, str):
        try:
            value = float(value)  # YAML 1.1 reads 1e7 (no dot) as a string
        except ValueError:
            pass
    return name, validate_value(by_name[name], value)


def load_params_file(path, node_names, specs):
    """Read a ROS 2 parameter YAML file (``--ros-args --params-file`` format).

    The sections ``/**`` and ``<node_name>`` (with or without a leading ``/``) for each of
    ``node_names`` are merged in that order; every ``ros__parameters`` mapping may nest
    (``beam: {length: 0.9}``) or use dotted keys. Only parameters in ``specs`` are taken;
    other parameters of the named sections are ignored when they are not in ``specs``
    only if ``specs`` is given as the full list of a node, so unknown keys are refused.

    Returns
    -------
    dict
        name -> validated value.

    Raises
    ------
    ParameterError
        Naming the file, the key and the rule.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as error:
        raise ParameterError(f'{path}: cannot read parameter file ({error.strerror})') from None
    try:
        document = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise ParameterError(f'{path}: not valid YAML ({error})') from None
    if not isinstance(document, dict):
        raise ParameterError(f'{path}: expected a mapping of node names to '
                             f'ros__parameters, found {type(document).__name__}')
    by_name = {s.name: s for s in specs}
    values = {}
    wanted = ['/**'] + [n for name in node_names for n in (name, '/' + name.lstrip('/'))]
    for section in wanted:
        if section not in document:
            continue
        body = document[section]
        if not isinstance(body, dict) or 'ros__parameters' not in body:
            raise ParameterError(f'{path}: section {section!r} must hold ros__parameters')
        flat = _flatten(body['ros__parameters'] or {}, '')
        for name, value in flat.items():
            if name not in by_name:
                if section == '/**':
                    continue  # shared section: parameters of other nodes live here too
                raise ParameterError(f'{path}: {section}: unknown parameter {name!r}')
            try:
                values[name] = validate_value(by_name[name], value)
            except ParameterError as error:
                raise ParameterError(f'{path}: {section}: {error}') from None
    return values


def _flatten(mapping, prefix):
    flat = {}
    for key, value in mapping.items():
        name = f'{prefix}{key}'
        if isinstance(value, dict):
            flat.update(_flatten(value, name + '.'))
        else:
            flat[name] = value
    return flat


def resolve_parameters(specs, params_file=None, node_names=(), sets=()):
    """Defaults, then a parameter file, then ``--set`` overrides.

    Returns
    -------
    dict
        name -> value for every spec.
    """
    values = {s.name: s.default for s in specs}
    if params_file is not None:
        values.update(load_params_file(params_file, node_names, specs))
    for text in sets:
        name, value = parse_set_option(text, specs)
        values[name] = value
    return values
