"""``design`` subcommand: design the sliding surface and analyse it against the full plant.

Parameters are resolved as the controller node resolves them: defaults, then a ROS parameter
file (sections ``/**`` and ``impedance_controller``), then ``--set name=value`` overrides.
``--plant-set beam.NAME=VALUE`` (or ``plant.modes``) changes only the plant the sampled loop is
closed with: the surface stays designed on the nominal ``beam.*``. The output adds the zeros
from u to the tip (non-minimum-phase ones limit the achievable impedance) and the contact mode
of each wall. Exit codes: 0 all analysed loops stable, 1 a design refused or a loop unstable,
2 bad input. For a ``controller.law`` other than ``sliding_mode`` the law's linear form is
analysed instead (the sampled spectral radius free and against each wall).
"""

import argparse
import json
import sys
from typing import Any, Sequence, TYPE_CHECKING

if TYPE_CHECKING:
    from flexlink_plant.model import BeamParameters
    from flexlink_impedance_controller.design.settings import ControllerSettings

# The design modules are imported by the functions that use them, not here: building the
# flexlink parser (register) imports this module, and needs none of them.

__all__ = ['register', 'design_command', 'NODE_NAME', 'add_parameter_options', 'resolve_design',
           'check_wall_stiffness']

#: Node whose parameter-file section is read.
NODE_NAME = 'impedance_controller'


def add_parameter_options(parser: argparse.ArgumentParser, set_help: str = '') -> None:
    """``--params-file`` and ``--set``, resolved by :func:`resolve_design`."""
    parser.add_argument('--params-file', metavar='FILE', default=None,
                        help='ROS 2 parameter YAML (sections /** and impedance_controller)')
    parser.add_argument('--set', metavar='NAME=VALUE', action='append', default=[],
                        dest='sets',
                        help='override a controller, beam.* or plant.modes parameter '
                             '(repeatable)' + set_help)


def resolve_design(params_file: str | None, sets: Sequence[str]
                   ) -> tuple[dict[str, Any], 'ControllerSettings', 'BeamParameters']:
    """The design parameters as the controller node resolves them.

    Defaults, then the parameter file (sections ``/**`` and :data:`NODE_NAME`), then ``sets``;
    the own parameters of the law they choose (:mod:`.law_parameters`) included.

    Parameters
    ----------
    params_file : path or None
    sets : sequence of str
        ``name=value`` overrides.

    Returns
    -------
    values : dict
    settings : ControllerSettings
    beam : BeamParameters

    Raises
    ------
    ParameterError
    """
    from flexlink_msgs_py.params import resolve_parameters
    from flexlink_plant.model import BeamParameters
    from flexlink_impedance_controller.control.law_parameters import (
        law_in_file, law_in_sets, law_name_in, law_own_specs)
    from flexlink_impedance_controller.design.settings import ControllerSettings, DESIGN_SPECS

    law = law_in_sets(sets)
    if law is None and params_file is not None:
        law = law_in_file(params_file, NODE_NAME)
    own = law_own_specs(law_name_in({'controller.law': law} if law else None))
    values = resolve_parameters(DESIGN_SPECS + own, params_file=params_file,
                                node_names=(NODE_NAME,), sets=sets,
                                extra_names={NODE_NAME: [spec.name for spec in own]})
    return values, ControllerSettings.from_values(values), BeamParameters.from_values(values)


def check_wall_stiffness(value: float, option: str = '--contact-stiffness',
                         positive: bool = False) -> float:
    """A wall stiffness of the command line by ``wall.stiffness``'s rule; return it [N/m].

    Parameters
    ----------
    value : float
    option : str
        The option, for the message.
    positive : bool
        Refuse 0 as well (free motion is checked anyway).

    Raises
    ------
    ParameterError
        Naming the option, the value and the rule.
    """
    from flexlink_msgs_py.params import ParameterError, validate_value
    from flexlink_plant.params import PLANT_SPECS

    wall_stiffness = next(spec for spec in PLANT_SPECS if spec.name == 'wall.stiffness')
    try:
        value = validate_value(wall_stiffness, value)
    except ParameterError as error:
        raise ParameterError(f'{option} {value!r} refused: {str(error).partition(": ")[2]} '
                             '[N/m] (the rule of wall.stiffness)') from None
    if positive and value <= 0.0:
        raise ParameterError(f'{option} {value!r} refused: must be > 0 [N/m] (free motion is '
                             'checked anyway)')
    return value


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``design`` subcommand to an argparse subparsers object."""
    parser = subparsers.add_parser(
        'design', help='design the sliding surface and check the sampled closed loop',
        description=__doc__)
    add_parameter_options(parser)
    parser.add_argument('--plant-set', metavar='NAME=VALUE', action='append', default=[],
                        dest='plant_sets',
                        help='change a beam.* or plant.modes parameter of the plant only; the '
                             'design keeps the nominal beam (repeatable)')
    parser.add_argument('--contact-stiffness', metavar='K', action='append', type=float,
                        default=None, dest='contact_stiffness',
                        help='wall stiffness k_e [N/m] to check (repeatable; default '
                             'validation.contact_stiffness)')
    parser.add_argument('--json', action='store_true', help='print the analysis as JSON')
    parser.set_defaults(func=design_command)


def design_command(args: argparse.Namespace) -> int:
    """``flexlink design``; return the exit code."""
    from flexlink_msgs_py.params import ParameterError
    from flexlink_plant.model import BeamParameters, ModalModel
    from flexlink_impedance_controller.control.law_interface import DEFAULT_LAW
    from flexlink_impedance_controller.design.closed_loop import analyze_design
    from flexlink_impedance_controller.design.errors import DesignError
    from flexlink_impedance_controller.design.surface import design_surface
    from flexlink_impedance_controller.design.text import (
        analysis_to_dict, format_analysis, format_limits, limits_to_dict)
    from flexlink_impedance_controller.runs.parameters import (
        parse_plant_sets, simulated_plant_values)

    try:
        values, settings, beam = resolve_design(args.params_file, args.sets)
        stiffnesses = args.contact_stiffness
        if stiffnesses is None:
            stiffnesses = list(settings.validation_contact_stiffness)
        for k in stiffnesses:
            check_wall_stiffness(k)
        plant_values = simulated_plant_values(values, parse_plant_sets(args.plant_sets),
                                              settings.design_modes)
        plant_beam = BeamParameters.from_values(plant_values)
        n_plant = plant_values['plant.modes']
    except (ParameterError, DesignError, TypeError, ValueError) as error:
        print(f'design: {error}', file=sys.stderr)
        return 2
    if settings.controller_law != DEFAULT_LAW:
        return _other_law(args, values, settings, ModalModel(plant_beam, n_plant), stiffnesses)
    try:
        design = design_surface(beam, settings)
    except DesignError as error:
        print(f'design refused: {error}', file=sys.stderr)
        return 1
    plant_model = ModalModel(plant_beam, n_plant)
    analysis = analyze_design(design, plant_model, stiffnesses)
    limits = limits_to_dict(design, plant_model, stiffnesses)
    changed = {name: plant_values[name] for name in plant_values
               if plant_values[name] != values[name]}
    if args.json:
        data = analysis_to_dict(analysis)
        data.update(limits)
        data['plant_changes'] = changed
        print(json.dumps(data, indent=2))
    else:
        if changed:
            print('plant only (design on the nominal beam): '
                  + ', '.join(f'{name} = {value:g}' for name, value in changed.items()))
        print(format_analysis(analysis))
        print(format_limits(limits))
    return 0 if all(r.stable for r in analysis.closed_loop) else 1


def _other_law(args, values, settings, plant_model, stiffnesses):
    """``flexlink design`` for a law other than the sliding-mode law: its linear form's loop.

    The law's own check builds its design (with ``validation.strict`` false, so that unstable
    contact loops are shown rather than refused); the sampled loop of its
    :class:`~.law_interface.LinearLaw` is then closed with the plant, free and against each
    wall (:func:`~.law_interface.sampled_linear_loop`).
    """
    import numpy as np

    from flexlink_impedance_controller.control.law_interface import (
        LawError, load_law, sampled_linear_loop)
    from flexlink_impedance_controller.design.errors import DesignError

    name = settings.controller_law
    try:
        law = load_law(name)
    except LawError as error:
        print(f'design: {error}', file=sys.stderr)
        return 2
    try:
        design = law.check(dict(values, **{'validation.strict': False}), plant_model)[0]
    except DesignError as error:
        print(f'design refused: {error}', file=sys.stderr)
        return 1
    linear = law.linear_form(design, plant_model)
    if linear is None:
        print(f'design: controller.law = {name!r} gives no linear form: no sampled loop to '
              'analyse', file=sys.stderr)
        return 2
    period, delay = settings.control_period, settings.control_delay_steps
    loops = []
    for k_e in [0.0] + [float(k) for k in stiffnesses]:
        eigenvalues = np.linalg.eigvals(sampled_linear_loop(linear, plant_model, k_e, period,
                                                            delay))
        k = int(np.argmax(np.abs(eigenvalues)))
        radius = float(np.abs(eigenvalues[k]))
        loops.append({'contact_stiffness': k_e, 'sampled_spectral_radius': radius,
                      'dominant_sampled_eigenvalue': [float(eigenvalues[k].real),
                                                      float(eigenvalues[k].imag)],
                      'stable': radius < 1.0})
    if args.json:
        print(json.dumps({'law': name, 'control_period': period, 'control_delay_steps': delay,
                          'n_plant': plant_model.n_modes, 'closed_loop': loops}, indent=2))
    else:
        print(f'controller.law = {name}: the sampled loop of its linear form at control.period '
              f'= {period:g} s with {plant_model.n_modes} plant modes')
        for loop in loops:
            wall = ('free motion' if loop['contact_stiffness'] == 0.0
                    else f'k_e = {loop["contact_stiffness"]:g} N/m')
            print(f'  {wall}: spectral radius {loop["sampled_spectral_radius"]:.6f} '
                  f'({"stable" if loop["stable"] else "unstable"})')
    return 0 if all(loop['stable'] for loop in loops) else 1
