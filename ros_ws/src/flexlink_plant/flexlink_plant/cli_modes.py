"""``modes`` subcommand: the modal table of the link and the truncation checks (no rclpy).

Parameters are resolved as the plant node resolves them: defaults, then a ROS parameter file
(sections ``/**`` and ``flexlink_plant``), then ``--set name=value`` overrides. Only the
``beam.*`` parameters and ``plant.modes`` change the output; the other plant parameters are
accepted (and validated) so that the plant's own parameter file can be given as it is.

The table lists, for every mode i, lambda_i, omega_i [rad/s and Hz], zeta_i, phi_i(l) and b_i
(``docs/plant.md``, "The link" and "Modes"). The convergence checks list, for n = 1 ..
plant.modes, the truncation residual k_t(n) (tends to 0), sum phi_i(l)^2 (tends to 1/M_t) and
the static tip compliance sum phi_i(l)^2 / omega_i^2 (tends to l^3 / (3 EI));
``docs/plant.md``, "Truncation checks".
Exit codes: 0 success, 2 bad input (file, parameter or argument).
"""

import argparse
import json
import math
import sys

__all__ = ['register', 'modes_command', 'NODE_NAME']

#: Node whose parameter-file section is read.
NODE_NAME = 'flexlink_plant'


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``modes`` subcommand to an argparse subparsers object.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        The ``flexlink`` command's subparsers.
    """
    parser = subparsers.add_parser(
        'modes', help='print the modal table and the truncation checks of the link',
        description=__doc__)
    parser.add_argument('--params-file', metavar='FILE', default=None,
                        help='ROS 2 parameter YAML (sections /** and flexlink_plant)')
    parser.add_argument('--set', metavar='NAME=VALUE', action='append', default=[],
                        dest='sets',
                        help='override a plant parameter, e.g. beam.tip_mass=0 or '
                             'plant.modes=6 (repeatable)')
    parser.add_argument('--json', action='store_true', help='print the result as JSON')
    parser.set_defaults(func=modes_command)


def _finite_or_none(value):
    """JSON has no infinity: return None for a non-finite float."""
    return float(value) if math.isfinite(value) else None


def _modes_report(values):
    """Compute the modal table and the convergence checks.

    Parameters
    ----------
    values : dict
        Resolved parameters holding every ``beam.*`` parameter and ``plant.modes``.

    Returns
    -------
    dict
        ``n_modes``, ``parameters`` (the beam and ``plant.modes``), ``modes`` (list of dicts
        with ``index``, ``lambda``, ``omega_rad_s``, ``omega_hz``, ``zeta``, ``phi_tip``,
        ``b``), the checks for ``n_modes`` modes (``k_t`` [m], ``sum_phi_tip_sq`` [1/kg],
        ``inverse_tip_mass`` [1/kg] or None without a tip mass, ``static_compliance`` and
        ``static_compliance_exact`` [m/N]) and ``convergence``, the same checks for every
        n = 1 .. ``n_modes``. Values are JSON-serialisable.
    """
    from flexlink_plant.model import BeamParameters, ModalModel
    from flexlink_plant.params import BEAM_SPECS

    beam = BeamParameters.from_values(values)
    n_modes = values['plant.modes']
    model = ModalModel(beam, n_modes)
    checks = model.convergence_checks()
    convergence = []
    for n in range(1, n_modes + 1):
        truncated = model if n == n_modes else ModalModel(beam, n)
        row = truncated.convergence_checks()
        convergence.append({'n_modes': n, 'k_t': float(row['k_t']),
                            'sum_phi_tip_sq': float(row['sum_phi_tip_sq']),
                            'static_compliance': float(row['static_compliance'])})
    parameters = {spec.name: values[spec.name] for spec in BEAM_SPECS}
    parameters['plant.modes'] = n_modes
    return {
        'n_modes': n_modes,
        'parameters': parameters,
        'modes': model.modal_table(),
        'k_t': float(checks['k_t']),
        'sum_phi_tip_sq': float(checks['sum_phi_tip_sq']),
        'inverse_tip_mass': _finite_or_none(checks['inverse_tip_mass']),
        'static_compliance': float(checks['static_compliance']),
        'static_compliance_exact': float(checks['static_compliance_exact']),
        'convergence': convergence,
    }


def _format_report(report):
    """Format a :func:`_modes_report` result as text tables.

    Parameters
    ----------
    report : dict
        As returned by :func:`_modes_report`.

    Returns
    -------
    str
        The modal table and the convergence table, without a trailing newline.
    """
    p = report['parameters']
    flexural_rigidity = p['beam.youngs_modulus'] * p['beam.area_moment']
    lines = [
        f"modes: {report['n_modes']} flexible mode(s); l = {p['beam.length']:g} m, "
        f'EI = {flexural_rigidity:.5g} N m^2, rho = {p["beam.mass_per_length"]:g} kg/m, '
        f'M_t = {p["beam.tip_mass"]:g} kg, delta = {p["beam.damping"]:g} s',
        '',
        f'{"i":>3} {"lambda":>10} {"omega [rad/s]":>14} {"omega [Hz]":>11} {"zeta":>11} '
        f'{"phi_i(l) [1/sqrt(kg)]":>22} {"b_i [m sqrt(kg)]":>17}',
    ]
    for mode in report['modes']:
        lines.append(f"{mode['index']:>3} {mode['lambda']:>10.5f} {mode['omega_rad_s']:>14.5g} "
                     f"{mode['omega_hz']:>11.5g} {mode['zeta']:>11.4e} "
                     f"{mode['phi_tip']:>22.6f} {mode['b']:>17.6f}")
    if not report['modes']:
        lines.append('  (rigid link: no flexible modes)')
    lines += [
        '',
        "convergence checks (docs/plant.md, 'Truncation checks'):",
        f'{"n":>3} {"k_t(n) [m]":>14} {"sum phi_i(l)^2 [1/kg]":>22} '
        f'{"sum phi_i(l)^2/omega_i^2 [m/N]":>31}',
    ]
    for row in report['convergence']:
        lines.append(f"{row['n_modes']:>3} {row['k_t']:>14.6e} {row['sum_phi_tip_sq']:>22.6f} "
                     f"{row['static_compliance']:>31.6e}")
    inverse_tip_mass = report['inverse_tip_mass']
    limit_mass = 'inf' if inverse_tip_mass is None else f'{inverse_tip_mass:.6f}'
    lines.append(f'{"lim":>3} {0.0:>14.6e} {"1/M_t = " + limit_mass:>22} '
                 f"{'l^3/(3EI) = ' + format(report['static_compliance_exact'], '.6e'):>31}")
    return '\n'.join(lines)


def modes_command(args: argparse.Namespace) -> int:
    """``flexlink modes``.

    Parameters
    ----------
    args : argparse.Namespace
        With ``params_file``, ``sets`` and ``json``.

    Returns
    -------
    int
        The exit code: 0 success, 2 bad input.
    """
    # The parameters and the model here, not at the top: building the flexlink parser
    # (register) imports this module, and needs neither.
    from flexlink_msgs_py.params import ParameterError, resolve_parameters
    from flexlink_plant.params import PLANT_SPECS

    try:
        values = resolve_parameters(PLANT_SPECS, params_file=args.params_file,
                                    node_names=(NODE_NAME,), sets=args.sets)
        report = _modes_report(values)
    except (ParameterError, TypeError, ValueError) as error:
        message = ' '.join(str(error).split())
        print(f'modes: {message}', file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(report, indent=2, allow_nan=False))
    else:
        print(_format_report(report))
    return 0
