"""ROS 2 parameter files read as ROS reads them, with flexlink's rules (no rclpy).

One reader for every parameter file flexlink takes: ``flexlink run``, ``batch``, ``design``,
``sweep`` and ``tune`` (``--params-file``), and the nodes at start-up (``--ros-args
--params-file``, ``-p``). The file itself is read as hostile input
(:func:`flexlink_msgs_py.yamlfile.read_yaml`: size, UTF-8, YAML, a key given twice).

Matching follows rcl and rclpy (Jazzy): a section is keyed by a node's fully qualified name
(``/arm1/flexlink_plant``; a key without the leading ``/`` gets one: ``flexlink_plant`` is
``/flexlink_plant``, the node in the root namespace only), where a token ``*`` stands for one
name and ``**`` for any number (``/**`` applies to every node, ``/**/flexlink_plant`` to the
plant in any namespace); namespaces may also nest as mappings (``arm1: {flexlink_plant:
{ros__parameters: ...}}``). Every section that matches a node applies to it, in the order
the sections first appear, a later one replacing a value of an earlier one; ``-p
name:=value`` overrides belong to the ``/**`` section (where it first appears, or at the end).

flexlink's rules on top, the same for the command line and the nodes:

* every section names a node of the flexlink graph (:data:`GRAPH_NODES`) or uses a
  wildcard for the node's name; a typo (``impedance_controler``) is refused with the
  nearest node name;
* every parameter of a section is one its node declares, or, in a section whose node name is
  a wildcard, one that some node of the graph declares; a typo is refused with the nearest
  known name;
* the command line runs one graph: a file that names nodes in two namespaces is refused, and
  the graph takes the one namespace the file names (``/arm1/impedance_controller`` applies
  to the run's controller); a section that applies to no node of that graph is refused.
"""

from dataclasses import dataclass
import difflib
import importlib
from pathlib import Path
import re
from typing import Any, Iterable, Mapping, NoReturn, Sequence

from flexlink_msgs_py.params import LIFECYCLE_SPECS, ParameterError
from flexlink_msgs_py.yamlfile import read_yaml

__all__ = ['ParameterFileError', 'Section', 'ParameterFile', 'read_parameter_file',
           'GRAPH_NODES', 'node_parameter_names', 'graph_parameter_names',
           'check_graph_file', 'ros_arguments', 'check_node_arguments', 'nearest']

#: The nodes of a flexlink graph, by name.
GRAPH_NODES = ('flexlink_plant', 'impedance_controller', 'scenario', 'bag_recorder',
               'bag_player')
#: Parameters rclpy declares on every node.
ROS_PARAMETERS = ('use_sim_time', 'start_type_description_service')
_LIFECYCLE = tuple(spec.name for spec in LIFECYCLE_SPECS)
#: Parameter names of each node: a spec table (``module:attribute``, imported when needed:
#: the plant's and the controller's live in their own packages) or the names.
_NODE_PARAMETERS = {
    'flexlink_plant': ('flexlink_plant.params:PLANT_SPECS', _LIFECYCLE),
    'impedance_controller': ('flexlink_impedance_controller.design.settings:CONTROLLER_NODE_SPECS',
                             _LIFECYCLE),
    'scenario': (None, ('scenario_file', 'duration', 'plant_node', 'controller_node')),
    'bag_recorder': (None, ('output', 'storage', 'scenario_file', 'split.period',
                            'idle_timeout') + _LIFECYCLE),
    'bag_player': (None, ('bag', 'rate', 'loop', 'start_offset', 'wait_for_subscribers')),
}
_TOKEN = re.compile(r'[A-Za-z_][A-Za-z0-9_]*')
_WILDCARDS = ('*', '**')
_ROS_PARAMETERS_KEY = 'ros__parameters'


class ParameterFileError(ParameterError):
    """A parameter file or override breaks a rule; the message names the file first."""

    #: A node reports it as it is (:func:`flexlink_msgs_py.ros.ros_params.startup_refusal`).
    names_its_file = True


def nearest(name: str, known: Iterable[str]) -> str:
    """`` (did you mean X?)`` for the known name nearest ``name``, or ''."""
    found = difflib.get_close_matches(str(name), sorted(known), n=1, cutoff=0.6)
    return f' (did you mean {found[0]}?)' if found else ''


def node_parameter_names(node: str) -> frozenset[str] | None:
    """The parameters node ``node`` declares (rclpy's own included), or None if unknown.

    None when the node's package is not installed: its parameters cannot be checked.
    """
    table, names = _NODE_PARAMETERS[node]
    found = set(ROS_PARAMETERS) | set(names)
    if table is not None:
        module, _, attribute = table.partition(':')
        try:
            specs = getattr(importlib.import_module(module), attribute)
        except ModuleNotFoundError:
            return None
        found |= {spec.name for spec in specs}
    return frozenset(found)


def graph_parameter_names() -> frozenset[str] | None:
    """Every parameter some node of the graph declares (None if a node's is unknown)."""
    found: set[str] = set()
    for node in GRAPH_NODES:
        names = node_parameter_names(node)
        if names is None:
            return None
        found |= names
    return frozenset(found)


@dataclass
class Section:
    """One node section of a parameter file.

    Attributes
    ----------
    key : str
        As written (nested namespaces joined with ``/``).
    name : str
        The fully qualified pattern: ``key`` with a leading ``/``.
    parameters : dict
        Dotted name -> value (nested mappings flattened).
    """

    key: str
    name: str
    parameters: dict[str, Any]

    @property
    def tokens(self) -> list[str]:
        """The name's tokens (namespace parts, then the node's name)."""
        return self.name.split('/')[1:]

    @property
    def node(self) -> str:
        """The node name the section is for (a wildcard for any node)."""
        return self.tokens[-1]

    @property
    def namespace(self) -> str | None:
        """The namespace the section names explicitly ('' for the root), or None when it
        holds a wildcard."""
        parts = self.tokens[:-1]
        if any(part in _WILDCARDS for part in parts):
            return None
        if self.node == '**':
            return None  # /arm1/** also reaches nodes below /arm1
        return ''.join('/' + part for part in parts)

    def applies_to(self, fqn: str) -> bool:
        """True when ROS applies this section to the node named ``fqn``."""
        pattern = ''.join(r'(/\w+)*' if token == '**' else r'(/\w+)' if token == '*'
                          else '/' + re.escape(token) for token in self.tokens)
        return re.fullmatch(pattern, fqn) is not None


@dataclass
class ParameterFile:
    """A parameter file's sections in ROS's order.

    Attributes
    ----------
    path : str
    sections : list of Section
    """

    path: str
    sections: list[Section]

    def overrides_for(self, fqn: str) -> dict[str, tuple[Any, str]]:
        """The values ROS gives the node ``fqn``: name -> (value, section key)."""
        values: dict[str, tuple[Any, str]] = {}
        for section in self.sections:
            if section.applies_to(fqn):
                for name, value in section.parameters.items():
                    values[name] = (value, section.key)
        return values


def _fail(path: str | Path, message: str) -> NoReturn:
    raise ParameterFileError(f'{path}: {message}')


def _flatten(path: str, key: str, mapping: dict[Any, Any], prefix: str, flat: dict[str, Any]
             ) -> None:
    for name, value in mapping.items():
        if not isinstance(name, str) or not name:
            _fail(path, f'section {key!r}: parameter names must be text, found {name!r}')
        dotted = prefix + name
        if isinstance(value, dict):
            if not value:
                _fail(path, f'section {key!r}: {dotted}: an empty mapping has no value')
            _flatten(path, key, value, dotted + '.', flat)
        elif dotted in flat:
            _fail(path, f'section {key!r}: {dotted} given twice (dotted and nested)')
        else:
            flat[dotted] = value


def _check_key(path: str, key: str) -> None:
    tokens = key.lstrip('/').split('/') if key not in ('/', '') else ['']
    if key.startswith('//') or not all(_TOKEN.fullmatch(t) or t in _WILDCARDS for t in tokens):
        _fail(path, f'section {key!r} is not a node name (names of letters, digits and _ '
              'joined by /, or the wildcards * and **)')


def _walk(path: str, mapping: dict[Any, Any], prefix: str, sections: list[Section],
          order: dict[str, Section]) -> None:
    for key, body in mapping.items():
        if not isinstance(key, str) or not key:
            _fail(path, f'{prefix + str(key)!r}: section names must be node names (text), '
                  f'found {key!r}')
        full = f'{prefix}/{key}' if prefix else key
        _check_key(path, full)
        if not isinstance(body, dict) or not body:
            _fail(path, f'section {full!r} must be a mapping holding ros__parameters, found '
                  f'{type(body).__name__ if body is not None else "nothing"}')
        if _ROS_PARAMETERS_KEY in body:
            others = sorted(str(k) for k in body if k != _ROS_PARAMETERS_KEY)
            if others:
                _fail(path, f'section {full!r}: only ros__parameters may sit beside a node, '
                      f'found {", ".join(others)}')
            parameters = body[_ROS_PARAMETERS_KEY]
            if parameters is None:
                parameters = {}
            if not isinstance(parameters, dict):
                _fail(path, f'section {full!r}: ros__parameters must be a mapping, found '
                      f'{type(parameters).__name__}')
            flat: dict[str, Any] = {}
            _flatten(path, full, parameters, '', flat)
            name = full if full.startswith('/') else '/' + full
            if name in order:  # one node named two ways (nested and flat): merged, as rcl
                order[name].parameters.update(flat)
            else:
                order[name] = Section(full, name, flat)
                sections.append(order[name])
        else:
            _walk(path, body, full, sections, order)


def read_parameter_file(path: str | Path) -> ParameterFile:
    """Read a ROS 2 parameter file; return its sections in ROS's order.

    Raises
    ------
    ParameterFileError
        The file cannot be read or is not a parameter file (one line naming it and why).
    """
    document, _ = read_yaml(path, 'parameter file', ParameterFileError)
    if not isinstance(document, dict) or not document:
        _fail(path, 'expected a mapping of node names to ros__parameters, found '
              f'{type(document).__name__ if document is not None else "an empty file"}')
    sections: list[Section] = []
    _walk(str(path), document, '', sections, {})
    return ParameterFile(str(path), sections)


def _check_names(path: str, section: Section, names: frozenset[str] | None) -> None:
    if names is None:
        return
    for name in section.parameters:
        if name not in names:
            whose = 'of any flexlink node' if section.node in _WILDCARDS else \
                f'of {section.node}'
            _fail(path, f'section {section.key!r}: unknown parameter {name!r}: not a '
                  f'parameter {whose}{nearest(name, names)}')


def _known_names(section: Section, cache: dict[str, frozenset[str] | None]
                 ) -> frozenset[str] | None:
    node = section.node
    if node not in cache:
        cache[node] = graph_parameter_names() if node in _WILDCARDS else \
            node_parameter_names(node)
    return cache[node]


def _check_section(path: str, section: Section, cache: dict[str, frozenset[str] | None],
                   nodes: Sequence[str] = GRAPH_NODES) -> None:
    node = section.node
    if node not in _WILDCARDS and node not in nodes:
        _fail(path, f'section {section.key!r}: no node of the flexlink graph is named '
              f'{node!r}{nearest(node, nodes)}; its nodes are {", ".join(GRAPH_NODES)}')
    _check_names(path, section, _known_names(section, cache))


def check_graph_file(parameter_file: ParameterFile,
                     extra_names: Mapping[str, Iterable[str]] | None = None) -> str:
    """Check a parameter file for the one graph a command runs; return its namespace.

    Parameters
    ----------
    parameter_file : ParameterFile
    extra_names : mapping, optional
        Node name -> parameter names the node declares beyond its table (the controller's
        law's own parameters): accepted in its own sections (not in wildcard sections,
        which every node checks against the graph's tables).

    Returns
    -------
    str
        The namespace the file names for its nodes ('' for the root, or when it names
        none): the graph's nodes are ``<namespace>/<node>``.

    Raises
    ------
    ParameterFileError
        A section for an unknown node, an unknown parameter, nodes in two namespaces, or a
        section that applies to no node of the graph.
    """
    path = parameter_file.path
    cache: dict[str, frozenset[str] | None] = {}
    # Only in the node's own sections: a node started by hand with the file checks a
    # wildcard section against every node's table (check_node_arguments), so does this.
    for node, names in (extra_names or {}).items():
        known = node_parameter_names(node)
        cache[node] = None if known is None else known | frozenset(names)
    for section in parameter_file.sections:
        _check_section(path, section, cache)
    named = sorted({s.namespace for s in parameter_file.sections if s.namespace is not None})
    if len(named) > 1:
        _fail(path, 'names nodes in the namespaces ' + ', '.join(n or '/' for n in named)
              + ': a run is one graph; give the sections of one namespace (or /**/<node> '
              'for any)')
    namespace = named[0] if named else ''
    graph = [f'{namespace}/{node}' for node in GRAPH_NODES]
    for section in parameter_file.sections:
        if not any(section.applies_to(fqn) for fqn in graph):
            _fail(path, f'section {section.key!r} applies to no node of a graph in '
                  f'{namespace or "the root namespace"} ({", ".join(graph)})')
    return namespace


def ros_arguments(args: Iterable[str]) -> list[tuple[str, ...]]:
    """The parameter arguments of a command line, in order.

    Parameters
    ----------
    args : sequence of str
        ``sys.argv``: only what lies inside ``--ros-args`` blocks (up to ``--``) counts.

    Returns
    -------
    list of tuple
        ``('file', path)`` for ``--params-file PATH``, ``('param', name, text)`` for ``-p``
        / ``--param name:=value``.
    """
    found: list[tuple[str, ...]] = []
    inside = False
    args = list(args)
    i = 0
    while i < len(args):
        arg = args[i]
        if arg == '--ros-args':
            inside = True
        elif arg == '--':
            inside = False
        elif inside and arg == '--params-file' and i + 1 < len(args):
            found.append(('file', args[i + 1]))
            i += 1
        elif inside and arg in ('-p', '--param') and i + 1 < len(args):
            name, _, text = args[i + 1].partition(':=')
            found.append(('param', name, text))
            i += 1
        elif inside and arg in ('-r', '--remap', '-e', '--enclave', '--log-level',
                                '--log-config-file') and i + 1 < len(args):
            i += 1
        i += 1
    return found


def check_node_arguments(args: Iterable[str], fqn: str, own_names: Iterable[str]) -> None:
    """Apply the command line's rules to a node's start-up arguments.

    Every ``--params-file`` is read as :func:`read_parameter_file` reads it (a file of over
    1 MiB, with a key given twice, not UTF-8, ... is refused), every section must name a
    node of the graph, every section that applies to the node ``fqn`` may hold only
    parameters it declares (``own_names``; any graph node's in a wildcard-named section, and
    its own there too for a node that is not one of the graph's),
    and every ``-p`` override (it applies to every node of the process) only ``own_names``.

    Parameters
    ----------
    args : sequence of str
        The command line (``sys.argv``).
    fqn : str
        The node's fully qualified name.
    own_names : iterable of str
        The parameters the node declares.

    Raises
    ------
    ParameterFileError
        Naming the file and section (or the ``-p`` argument), the parameter and the nearest
        known name.
    """
    own = frozenset(own_names)
    name = fqn.rsplit('/', 1)[-1]
    cache: dict[str, frozenset[str] | None] = {name: own}
    if name not in GRAPH_NODES:
        # a node beside the graph (a viewer) or a renamed one: a section for every node may
        # hold its own parameters too
        graph = graph_parameter_names()
        for wildcard in _WILDCARDS:
            cache[wildcard] = None if graph is None else graph | own
    nodes = GRAPH_NODES + (() if name in GRAPH_NODES else (name,))  # a renamed node
    for entry in ros_arguments(args):
        if entry[0] == 'param':
            _, parameter, text = entry
            if parameter not in own:
                raise ParameterFileError(
                    f'-p {parameter}:={text}: unknown parameter {parameter!r} of '
                    f'{name}{nearest(parameter, own)}')
            continue
        parameter_file = read_parameter_file(entry[1])
        for section in parameter_file.sections:
            if section.node not in _WILDCARDS and section.node not in nodes:
                _check_section(parameter_file.path, section, cache, nodes)  # unknown node
            if section.applies_to(fqn):
                _check_section(parameter_file.path, section, cache, nodes)
