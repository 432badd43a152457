"""Parameter specifications shared by nodes and command-line tools (no rclpy).

A :class:`ParamSpec` says a parameter's name, type, default, unit, range and whether it may
change while a node runs. Nodes turn specs into ROS parameter declarations (see
:mod:`flexlink_msgs_py.ros.ros_params`); command-line tools use the same specs to validate
``--set name=value`` overrides and ROS parameter files, so a value is judged by one rule
everywhere.
"""

import dataclasses
from dataclasses import dataclass
import math
import numbers
import re
from pathlib import Path
from typing import (Any, Callable, ClassVar, Iterable, Iterator, Mapping, Optional, Self,
                    Sequence, TYPE_CHECKING, TypeVar)

import yaml

from flexlink_msgs_py.errors import InputError

__all__ = ['ParamSpec', 'ParamTable', 'ParameterError', 'ParameterTypeError', 'typed_settings',
           'TypedSettings', 'validate_value', 'parse_set_option', 'load_params_file',
           'resolve_parameters', 'flatten_parameters', 'markdown_table', 'LIFECYCLE_SPECS']


class ParameterError(InputError):
    """A parameter value, file or override breaks its rule."""


class ParameterTypeError(ParameterError, TypeError):
    """A parameter value has the wrong type (also a ``TypeError``)."""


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
    low: Optional[float] = None
    high: Optional[float] = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple[str, ...] = ()
    read_only: bool = False

    def rule(self) -> str:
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


def _digits(value: object) -> str:
    """``value`` for a message: a huge integer by its number of digits."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10 ** 20:
        return f'an integer of {len(str(abs(value)))} digits'
    return repr(value)


def _check_number(spec: ParamSpec, value: Any, label: str) -> None:
    if isinstance(value, int) and abs(value) >= 10 ** 300:  # beyond every range, and floats
        raise ParameterError(f'{label} = {_digits(value)} refused: must be {spec.rule()}')
    if not math.isfinite(value):
        raise ParameterError(f'{label} = {value!r} refused: must be finite ({spec.rule()})')
    if spec.low is not None and (value < spec.low or (spec.low_open and value == spec.low)):
        raise ParameterError(f'{label} = {value!r} refused: must be {spec.rule()}')
    if spec.high is not None and (value > spec.high or (spec.high_open and value == spec.high)):
        raise ParameterError(f'{label} = {value!r} refused: must be {spec.rule()}')


def validate_value(spec: ParamSpec, value: Any) -> Any:
    """Check ``value`` against ``spec`` and return it converted to the spec's type.

    Integers are accepted for float parameters; nothing else is converted.

    Raises
    ------
    ParameterError
        With the parameter's name, the value and the rule it breaks.
    """
    label = spec.name
    if spec.kind is float:
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise ParameterTypeError(f'{label} = {value!r} refused: must be a float '
                                     f'({spec.rule()}), found {type(value).__name__}')
        try:
            value = float(value)
        except OverflowError:
            raise ParameterError(f'{label} = {_digits(value)} refused: must be '
                                 f'{spec.rule()}') from None
        _check_number(spec, value, label)
    elif spec.kind is int:
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise ParameterTypeError(f'{label} = {value!r} refused: must be an integer '
                                     f'({spec.rule()}), found {type(value).__name__}')
        value = int(value)
        _check_number(spec, value, label)
    elif spec.kind is bool:
        if type(value).__name__ == 'bool_':
            value = bool(value)  # numpy.bool_
        if not isinstance(value, bool):
            raise ParameterTypeError(f'{label} = {value!r} refused: must be a bool, found '
                                     f'{type(value).__name__}')
    elif spec.kind is str:
        if not isinstance(value, str):
            raise ParameterTypeError(f'{label} = {value!r} refused: must be a string, found '
                                     f'{type(value).__name__}')
        if spec.choices and value not in spec.choices:
            raise ParameterError(f'{label} = {value!r} refused: must be {spec.rule()}')
    elif spec.kind is list:
        if not isinstance(value, (list, tuple)):
            raise ParameterTypeError(f'{label} = {value!r} refused: must be a list of floats, '
                                     f'found {type(value).__name__}')
        converted = []
        for i, item in enumerate(value):
            if isinstance(item, bool) or not isinstance(item, numbers.Real):
                raise ParameterTypeError(f'{label}[{i}] = {item!r} refused: must be a float')
            _check_number(spec, item, f'{label}[{i}]')
            converted.append(float(item))
        value = converted
    else:  # pragma: no cover - a programming error in a spec table
        raise TypeError(f'unsupported parameter kind {spec.kind!r} for {label}')
    return value


def _parse_value(spec: ParamSpec, raw: str, label: str) -> Any:
    """Read the text ``raw`` as a value of ``spec`` (YAML: ``1e-3``, ``true``, ``[1, 2]``).

    Parameters
    ----------
    spec : ParamSpec
    raw : str
        The text after ``name=``.
    label : str
        Prefix of error messages (for example ``--set 'a=b'``).

    Returns
    -------
    object
        The validated value.
    """
    value: Any = _plain_number(spec, raw)
    if value is None:
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError as error:
            reason = ' '.join(str(error).split())
            raise ParameterError(f'{label}: value is not valid YAML ({reason})') from None
    if spec.kind is str and not isinstance(value, str):
        value = raw.strip()
    if spec.kind is float and isinstance(value, str):
        try:
            value = float(value)  # YAML 1.1 reads 1e7 (no dot) as a string
        except ValueError:
            pass
    if spec.kind is list and isinstance(value, list):
        value = [float(item) if isinstance(item, str) and _is_float(item) else item
                 for item in value]
    try:
        return validate_value(spec, value)
    except ParameterError as error:
        raise ParameterError(f'{label}: {error}') from None


#: Texts that YAML reads as a decimal integer: no leading zero (YAML 1.1 reads 010 as 8).
_DECIMAL_INTEGER = re.compile(r'[-+]?(?:0|[1-9][0-9]*)')
#: Texts that YAML reads as a float, or as a string that float() then reads, to the same value.
_DECIMAL_FLOAT = re.compile(r'[-+]?(?:[0-9]+\.[0-9]*|\.[0-9]+|[0-9]+(?=[eE]))'
                            r'(?:[eE][-+]?[0-9]+)?')


def _plain_number(spec: ParamSpec, raw: str) -> int | float | None:
    """The number ``raw`` reads as for a numeric ``spec``, without the YAML parser; else None.

    A shortcut of :func:`_parse_value` for the values sweeps write (``--set k=17.3``): about
    1 ms of YAML parsing each. It answers only where the YAML route gives the same value.
    """
    if spec.kind not in (int, float):
        return None
    text = raw.strip()
    if _DECIMAL_INTEGER.fullmatch(text):
        return int(text)
    if spec.kind is float and _DECIMAL_FLOAT.fullmatch(text):
        return float(text)
    return None


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def parse_set_option(text: str, specs: Iterable[ParamSpec], option: str = '--set'
                     ) -> tuple[str, Any]:
    """Parse one ``--set name=value`` override.

    The value is read as YAML (``1e-3``, ``true``, ``[1, 2]``, ``lockstep``) and validated
    against the spec of ``name``.

    Parameters
    ----------
    text : str
        ``name=value``.
    specs : iterable of ParamSpec or ParamTable
        The parameters that may be set.
    option : str
        The option's name, for messages.

    Returns
    -------
    (str, object)
        The name and the validated value.
    """
    if not isinstance(text, str) or '=' not in text:
        raise ParameterError(f'{option} {text!r}: expected NAME=VALUE')
    name, _, raw = text.partition('=')
    name = name.strip()
    by_name = {s.name: s for s in specs}
    if name not in by_name:
        raise ParameterError(f'{option} {text!r}: unknown parameter {name!r}; known: '
                             + ', '.join(sorted(by_name)))
    return name, _parse_value(by_name[name], raw, f'{option} {text!r}')


def load_params_file(path: str | Path, node_names: Sequence[str], specs: Iterable[ParamSpec],
                     extra_names: Mapping[str, Iterable[str]] | None = None) -> dict[str, Any]:
    """Read a ROS 2 parameter file (``--ros-args --params-file`` format) for a command.

    The file is read and matched as ROS does (:mod:`flexlink_msgs_py.paramfile`): each of
    ``node_names`` gets the values of every section that applies to it, in ROS's order, in
    the namespace the file names for the graph (the root when it names none). The file is
    checked for the one graph a command runs: a section for a node not in the graph, a
    parameter no node declares, nodes in two namespaces or a section that applies to no node
    of the graph are refused. Sections may nest (``beam: {length: 0.9}``) or use dotted
    keys.

    Parameters
    ----------
    path : path
    node_names : sequence of str
        The nodes whose values are wanted (graph node names), merged in order.
    specs : iterable of ParamSpec
        The parameters taken; other parameters those nodes declare are left out.
    extra_names : mapping, optional
        Node name -> parameter names it declares beyond its table (a controller's law's own
        parameters), accepted in its own sections.

    Returns
    -------
    dict
        name -> validated value.

    Raises
    ------
    ParameterError
        Naming the file, the section, the key and the rule.
    """
    from flexlink_msgs_py.paramfile import check_graph_file, read_parameter_file

    parameter_file = read_parameter_file(path)
    namespace = check_graph_file(parameter_file, extra_names)
    by_name = {s.name: s for s in specs}
    values: dict[str, Any] = {}
    for node in node_names:
        found = parameter_file.overrides_for(f'{namespace}/{node.lstrip("/")}')
        for name, (value, section) in found.items():
            if name not in by_name:
                continue  # a parameter of the node that the command does not use
            try:
                values[name] = validate_value(by_name[name], value)
            except ParameterError as error:
                raise ParameterError(f'{path}: section {section!r}: {error}') from None
    return values


def flatten_parameters(mapping: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    """Nested parameter mapping (``beam: {length: 0.9}``) to dotted names."""
    flat: dict[str, Any] = {}
    for key, value in mapping.items():
        name = f'{prefix}{key}'
        if isinstance(value, dict):
            flat.update(flatten_parameters(value, name + '.'))
        else:
            flat[name] = value
    return flat


def resolve_parameters(specs: Iterable[ParamSpec], params_file: str | Path | None = None,
                       node_names: Sequence[str] = (),
                       scenario: Mapping[str, Any] | None = None, sets: Sequence[str] = (),
                       where: str = 'scenario',
                       extra_names: Mapping[str, Iterable[str]] | None = None) -> dict[str, Any]:
    """The one precedence of parameter values: defaults < file < scenario < ``--set``.

    Parameters
    ----------
    specs : iterable of ParamSpec or ParamTable
    params_file : path, optional
        ROS parameter file; sections ``/**`` and each of ``node_names``.
    node_names : sequence of str
        Node sections of the file to read, in order.
    scenario : mapping, optional
        name -> value from a scenario file (names not in ``specs`` are skipped: a scenario
        holds the parameters of several nodes).
    sets : sequence of str
        ``name=value`` texts; every name must be in ``specs``.
    where : str
        Label of the scenario layer in messages.
    extra_names : mapping, optional
        Node name -> names it declares beyond its table, accepted in the file
        (:func:`load_params_file`).

    Returns
    -------
    dict
        name -> validated value for every spec.
    """
    specs = tuple(specs)
    by_name = {s.name: s for s in specs}
    values = {s.name: s.default for s in specs}
    if params_file is not None:
        values.update(load_params_file(params_file, node_names, specs, extra_names))
    for name, value in (scenario or {}).items():
        if name in by_name:
            try:
                values[name] = validate_value(by_name[name], value)
            except ParameterError as error:
                raise ParameterError(f'{where}: {error}') from None
    for text in sets:
        name, value = parse_set_option(text, specs)
        values[name] = value
    return values


class ParamTable:
    """An ordered table of :class:`ParamSpec`: the one declaration of a group of parameters.

    Parameters
    ----------
    specs : iterable of ParamSpec
        Unique names.
    prefix : str
        Stripped from every name to give the field of the typed settings built from the
        table (``beam.length`` -> ``length`` with prefix ``'beam.'``); the remaining dots
        become underscores (``impedance.mass`` -> ``impedance_mass``).

    Notes
    -----
    A table iterates over its specs, so it is accepted wherever a sequence of specs is.
    """

    def __init__(self, specs: Iterable[ParamSpec], prefix: str = '') -> None:
        self.specs = tuple(specs)
        self.prefix = prefix
        self.by_name: dict[str, ParamSpec] = {}
        for spec in self.specs:
            if not isinstance(spec, ParamSpec):
                raise TypeError(f'expected ParamSpec, found {type(spec).__name__}')
            if spec.name in self.by_name:
                raise ValueError(f'parameter {spec.name!r} declared twice')
            if not spec.name.startswith(prefix):
                raise ValueError(f'parameter {spec.name!r} lacks the prefix {prefix!r}')
            self.by_name[spec.name] = spec

    def __iter__(self) -> Iterator[ParamSpec]:
        return iter(self.specs)

    def __len__(self) -> int:
        return len(self.specs)

    def __contains__(self, name: object) -> bool:
        return name in self.by_name

    def __add__(self, other: Iterable[ParamSpec]) -> tuple[ParamSpec, ...]:
        return tuple(self.specs) + tuple(other)

    def __radd__(self, other: Iterable[ParamSpec]) -> tuple[ParamSpec, ...]:
        return tuple(other) + tuple(self.specs)

    @property
    def names(self) -> tuple[str, ...]:
        """Parameter names, in table order."""
        return tuple(self.by_name)

    def field(self, name: str) -> str:
        """Field name of parameter ``name`` in the typed settings."""
        return name[len(self.prefix):].replace('.', '_')

    def defaults(self) -> dict[str, Any]:
        """name -> default value."""
        return {spec.name: _copy_default(spec.default) for spec in self.specs}

    def validate(self, values: Mapping[str, Any], where: str = '') -> dict[str, Any]:
        """Validated copy of ``values`` (names of this table only), defaults filled in.

        Keys that are not parameters of this table are ignored: a value dict often holds
        the parameters of several tables (a node's, a run's).
        """
        checked = self.defaults()
        for name, spec in self.by_name.items():
            if name in values:
                try:
                    checked[name] = validate_value(spec, values[name])
                except ParameterError as error:
                    raise ParameterError(f'{where}{error}') from None
        return checked


def _copy_default(value: Any) -> Any:
    return list(value) if isinstance(value, (list, tuple)) else value


if TYPE_CHECKING:
    class TypedSettings:
        """The members :func:`typed_settings` adds to a settings class, for type checkers."""

        TABLE: ClassVar['ParamTable']

        @classmethod
        def from_values(cls, values: Mapping[str, Any]) -> Self: ...

        @classmethod
        def defaults(cls, **changes: Any) -> Self: ...

        def replace(self, **changes: Any) -> Self: ...

        def as_values(self) -> dict[str, Any]: ...
else:
    #: The base of a settings class: ``object`` at run time (:func:`typed_settings` adds the
    #: members), the declaration of those members for type checkers.
    TypedSettings = object


_Settings = TypeVar('_Settings', bound=type)


def typed_settings(table: ParamTable) -> Callable[[_Settings], _Settings]:
    """Class decorator: a frozen dataclass whose fields are the parameters of ``table``.

    The decorated class declares the fields (with types, no defaults: the defaults live in
    the table) and may define ``_check(self)`` for rules across fields. The decorator makes
    it a frozen dataclass that validates every field with its spec on construction (list
    parameters are stored as tuples), checks that the fields are exactly the table's, and
    adds:

    ``from_values(values)``
        Build from a dict keyed by parameter name; missing names take their defaults,
        other keys are ignored.
    ``defaults(**fields)``
        The defaults, with some fields replaced.
    ``replace(**fields)``
        A validated copy with fields replaced.
    ``as_values()``
        A dict keyed by parameter name (lists as lists).
    ``TABLE``
        The table.

    Raises
    ------
    ParameterError
        On construction, naming the parameter, the value and its rule.
    """
    def decorate(cls: Any) -> Any:
        extra_check = cls.__dict__.get('_check')

        def __post_init__(self: Any) -> None:
            for spec in table.specs:
                key = table.field(spec.name)
                value = validate_value(spec, getattr(self, key))
                if spec.kind is list:
                    value = tuple(value)
                object.__setattr__(self, key, value)
            if extra_check is not None:
                extra_check(self)

        cls.__post_init__ = __post_init__
        cls = dataclass(frozen=True)(cls)
        declared = [f.name for f in dataclasses.fields(cls)]
        expected = [table.field(name) for name in table.names]
        if sorted(declared) != sorted(expected):
            raise TypeError(f'{cls.__name__} fields {declared} differ from its parameter '
                            f'table {expected}')

        def from_values(klass: Any, values: Mapping[str, Any]) -> Any:
            merged = table.defaults()
            merged.update({name: values[name] for name in table.names if name in values})
            return klass(**{table.field(name): value for name, value in merged.items()})

        def defaults(klass: Any, **changes: Any) -> Any:
            return klass.from_values({}).replace(**changes)

        def replace(self: Any, **changes: Any) -> Any:
            return dataclasses.replace(self, **changes)

        def as_values(self: Any) -> dict[str, Any]:
            return {name: _copy_default(getattr(self, table.field(name)))
                    for name in table.names}

        cls.from_values = classmethod(from_values)
        cls.defaults = classmethod(defaults)  # type: ignore[arg-type]  # klass by position
        cls.replace = replace
        cls.as_values = as_values
        cls.TABLE = table
        return cls
    return decorate


def markdown_table(specs: Iterable[ParamSpec], live_column: bool = True) -> str:
    """The README's table of ``specs``: parameter, default, unit and rule, live.

    Parameters
    ----------
    specs : iterable of ParamSpec
    live_column : bool
        Include the column that says whether a running node accepts a change.

    Returns
    -------
    str
        Markdown, one row per parameter, generated from the specs (the README's tables
        are checked against it by the test suite).
    """
    head = '| parameter | default | unit | rule | description |'
    rule = '|---|---|---|---|---|'
    if live_column:
        head += ' live |'
        rule += '---|'
    rows = [head, rule]
    for spec in specs:
        default = spec.default
        if isinstance(default, (list, tuple)):
            default = '[' + ', '.join(f'{v:g}' for v in default) + ']'
        elif isinstance(default, bool):
            default = str(default).lower()
        elif isinstance(default, float):
            default = f'{default:g}'
        description = spec.description.replace('|', '\\|')
        row = (f'| `{spec.name}` | {default} | {spec.unit or "-"} | {spec.rule()} | '
               f'{description} |')
        if live_column:
            row += ' read-only |' if spec.read_only else ' yes |'
        rows.append(row)
    return '\n'.join(rows) + '\n'


#: Declared by the plant, the controller and the recorder: what a node does when the
#: scenario reports the end of the run. ``flexlink run`` supervises its nodes and sets it
#: false; a graph started by hand ends by itself.
LIFECYCLE_SPECS = (
    ParamSpec('run.exit_on_end', bool, True,
              'Exit once the scenario reports the end of the run (scenario_events end) and '
              'the last messages are through; false keeps the node running'),
)
