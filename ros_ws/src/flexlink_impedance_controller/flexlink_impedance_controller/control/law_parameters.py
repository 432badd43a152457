"""A law's own parameters on the one parameter route (no rclpy).

A control law (:mod:`.law_interface`) reads controller parameters (its ``parameters`` table).
Names of that table that are not the controller's (``settings.CONTROLLER_NODE_SPECS``) are the
law's *own* parameters: the chosen law's table is then part of the route. Parameter files (the
``impedance_controller`` section), scenario files (``free.gains``, ``pinned`` and, for a live
one, ``contact.gains``) and ``--set`` accept them for the law that ``controller.law`` names,
the controller node declares them (a ``ParameterDescriptor`` each) and validates live changes
of them in its on-set callback through the law's ``check``.

Naming rule (checked when the law is loaded, :func:`check_own_specs`): an own parameter is
``<law name>.<parameter>``, ``<law name>`` the law's ``name`` attribute (a lower-case
identifier that is not the family of an existing parameter: ``impedance``, ``beam``, ...),
for example ``hub_impedance.force_feedback``. The built-in ``collocated_pd`` law's
``collocated.*`` parameters predate the rule and live on the controller's table.

The law is found in the route's layers in the one precedence (``--set`` over the scenario's
``pinned`` over its ``free.gains`` over the parameter file; the built-in ``sliding_mode``
when none names one): :func:`law_name_in`.
"""

from pathlib import Path
import re
from typing import Any, Iterable, Mapping, Optional

from flexlink_msgs_py.params import parse_set_option, ParamSpec
from flexlink_plant.params import PLANT_SPECS

from flexlink_impedance_controller.control.law_interface import (
    ControlLaw, DEFAULT_LAW, LawError, load_law)
from flexlink_impedance_controller.design.settings import (
    CONTROLLER_NODE_SPECS, CONTROLLER_SPECS, SWITCHABLE_PREFIXES)

__all__ = ['own_specs', 'check_own_specs', 'law_own_specs', 'law_name_in',
           'controller_node_specs', 'controller_specs', 'switchable_names',
           'law_in_sets', 'law_in_file', 'LAW_NAME_RULE']

_CONTROLLER_NAMES = frozenset(spec.name for spec in CONTROLLER_NODE_SPECS)
#: Families (the text before the first dot) of every existing plant and controller
#: parameter: a law's name may not be one of them.
_FAMILIES = frozenset(spec.name.split('.', 1)[0] for spec in PLANT_SPECS + CONTROLLER_NODE_SPECS)
_LAW_NAME = re.compile(r'[a-z][a-z0-9_]{0,39}')
_OWN_NAME = re.compile(r'[a-z][a-z0-9_]*(\.[a-z][a-z0-9_]*)+')
#: The rule for a law's own parameter names, in refusal messages.
LAW_NAME_RULE = ("a law's own parameters are named <law name>.<parameter> (lower-case "
                 'letters, digits, _), <law name> its name attribute')


def own_specs(law: type[ControlLaw]) -> tuple[ParamSpec, ...]:
    """The law's own parameters: the specs of ``law.parameters`` the controller lacks.

    Parameters
    ----------
    law : type
        A control-law class.

    Returns
    -------
    tuple of ParamSpec
        In the law's table order (empty for a law that reads only controller parameters).
    """
    return tuple(spec for spec in law.parameters.specs if spec.name not in _CONTROLLER_NAMES)


def check_own_specs(law: type[ControlLaw], label: str) -> None:
    """Refuse own parameters that break the naming rule (:data:`LAW_NAME_RULE`).

    Parameters
    ----------
    law : type
        A control-law class.
    label : str
        ``controller.law = '...'``, the start of the message.

    Raises
    ------
    LawError
        One line naming the law, the parameter and the rule.
    """
    own = own_specs(law)
    if not own:
        return
    class_name = law.__name__
    name = getattr(law, 'name', '')
    if not (isinstance(name, str) and _LAW_NAME.fullmatch(name)) or name in _FAMILIES:
        raise LawError(f'{label} refused: {class_name}.parameters names '
                       f'{", ".join(s.name for s in own)}, not controller parameters, and its '
                       f'name {name!r} cannot namespace them (a lower-case identifier that is '
                       f'not one of {", ".join(sorted(_FAMILIES))})')
    for spec in own:
        if not (_OWN_NAME.fullmatch(spec.name) and spec.name.startswith(name + '.')):
            raise LawError(f'{label} refused: {class_name}.parameters names {spec.name}, not '
                           f'a controller parameter nor {name}.<parameter> ({LAW_NAME_RULE})')
        if not isinstance(spec, ParamSpec) or spec.kind not in (float, int, bool, str, list):
            raise LawError(f'{label} refused: {class_name}.parameters: {spec.name} has no '
                           'parameter kind the route carries (float, int, bool, str, list)')


def law_own_specs(name: str) -> tuple[ParamSpec, ...]:
    """The own parameters of the law ``controller.law = name`` names.

    Raises
    ------
    LawError
        When ``name`` names no usable law (:func:`~.law_interface.load_law`).
    """
    return own_specs(load_law(name))


def law_name_in(*layers: Optional[Mapping[str, Any]]) -> str:
    """``controller.law`` of the highest layer that gives it (first given first), or the
    default law.

    Parameters
    ----------
    *layers : mapping or None
        Parameter name -> value, highest precedence first.
    """
    for layer in layers:
        if layer and 'controller.law' in layer:
            law: str = layer['controller.law']
            return law
    return DEFAULT_LAW


def law_in_sets(sets: Iterable[Any]) -> Optional[str]:
    """``controller.law`` of ``--set NAME=VALUE`` texts (the last one), or None.

    Raises
    ------
    ParameterError
        When its value breaks the parameter's rule.
    """
    law: Optional[str] = None
    for text in sets:
        if isinstance(text, str) and text.partition('=')[0].strip() == 'controller.law':
            law = parse_set_option(text, CONTROLLER_SPECS)[1]
    return law


def law_in_file(params_file: str | Path, node: str) -> Optional[str]:
    """``controller.law`` that a parameter file gives the node ``node``, or None.

    Read before the file's names are checked: the law's own parameters are names of the
    controller's section only for the law the file (or a higher layer) chooses.
    """
    from flexlink_msgs_py.paramfile import read_parameter_file

    parameter_file = read_parameter_file(params_file)
    named = sorted({s.namespace for s in parameter_file.sections if s.namespace is not None})
    namespace = named[0] if named else ''
    found = parameter_file.overrides_for(f'{namespace}/{node}').get('controller.law')
    return found[0] if found and isinstance(found[0], str) else None


def controller_node_specs(name: str) -> tuple[ParamSpec, ...]:
    """Every parameter of the controller node running ``controller.law = name``."""
    return tuple(CONTROLLER_NODE_SPECS) + law_own_specs(name)


def controller_specs(name: str) -> tuple[ParamSpec, ...]:
    """The controller's own parameters (``CONTROLLER_SPECS``) and the law's."""
    return tuple(CONTROLLER_SPECS) + law_own_specs(name)


def switchable_names(name: str) -> tuple[str, ...]:
    """What a scenario's ``contact.gains`` may switch for the law: the families of
    ``SWITCHABLE_PREFIXES`` and the law's own live parameters (names, used as prefixes)."""
    return tuple(SWITCHABLE_PREFIXES) + tuple(spec.name for spec in law_own_specs(name)
                                              if not spec.read_only)
