"""The report of one run: ``report.md`` with the set-up, the verdicts, the claims and key
numbers, and CSV tables (no rclpy).

``report.md`` starts with the run's set-up, from its effective scenario
(:func:`~.data.run_setup`): scenario, duration, wall, both gain sets with their sliding
poles, ``control.period``, ``plant.step``, the command delay and any ``--set`` /
``--plant-set``. For a run of a tuned scenario it adds the paper's vibration-pole rule against
the tuned design (:func:`tuned_comparison`, one batch run of the untuned scenario). CSV tables
are written in full precision with the unit of each column in its header (:func:`write_csv`).
"""

import math
from pathlib import Path
from typing import Any

import numpy as np

from flexlink_impedance_controller.analysis.claims import format_number
from flexlink_impedance_controller.analysis.figures import write_figures
from flexlink_impedance_controller.analysis.metrics import comparison_numbers, summarize
from flexlink_impedance_controller.control.law_interface import DEFAULT_LAW
from flexlink_impedance_controller.runs.data import run_scenario, run_setup, RunData, RunSetup
from flexlink_impedance_controller.design.settings import SWITCHABLE_PREFIXES
from flexlink_impedance_controller.analysis.verdicts import CONFIDENCE

__all__ = ['write_report', 'report_text', 'tuned_comparison', 'write_csv', 'setup_lines']


def _poles_text(poles):
    return ', '.join(f'{p.real:.4g} +/- {abs(p.imag):.4g}j' if p.imag else f'{p.real:.4g}'
                     for p in poles)


def _law_gain_rows(label, values):
    """The gains of a law other than the sliding-mode law: the values its table reads."""
    from flexlink_impedance_controller.control.law_interface import LawError, load_law
    from flexlink_impedance_controller.control.law_parameters import own_specs

    name = values['controller.law']
    try:
        law = load_law(name)
        own = {spec.name for spec in own_specs(law)}  # the law's own parameters too
        names = [spec.name for spec in law.parameters.specs
                 if spec.name.startswith(SWITCHABLE_PREFIXES) or spec.name in own]
    except LawError:
        names = []

    def text(value):
        return f'{value:g}' if isinstance(value, (int, float)) and \
            not isinstance(value, bool) else repr(value)
    gains = ', '.join(f'{n} = {text(values[n])}' for n in names if n in values)
    return [(f'{label} gains', f'controller.law = {name}' + (f'; {gains}' if gains else ''))]


def _gain_rows(label, values, poles, explicit):
    if values.get('controller.law', DEFAULT_LAW) != DEFAULT_LAW:
        return _law_gain_rows(label, values)
    rows = [(f'{label} gains',
             f'M = {values["impedance.mass"]:g} kg, C = {values["impedance.damping"]:g} N s/m, '
             f'K = {values["impedance.stiffness"]:g} N/m, omega_0 = '
             f'{values["impedance.bandwidth"]:g} rad/s; reaching k = {values["reaching.k"]:g} '
             f'm/s^2, alpha = {values["reaching.alpha"]:g} 1/s, beta = '
             f'{values["reaching.beta"]:g} 1/s^2, phi = {values["reaching.boundary_layer"]:g} '
             'm/s')]
    rule = ('vibration.poles' if explicit else
            f'the rule -alpha_v zeta_i omega_i +/- j omega_i, alpha_v = '
            f'{values["vibration.alpha"]:g}')
    impedance = [p for p in poles[:2] if p.imag >= 0] if poles[0].imag else poles[:2]
    vibration = [p for p in poles[2:] if p.imag >= 0]
    rows.append((f'{label} sliding poles [rad/s]',
                 f'impedance {_poles_text(impedance)}; vibration '
                 f'{_poles_text(vibration) or "none"} ({rule})'))
    return rows


def _assignments(values):
    return ', '.join(f'{name} = {value!r}' for name, value in values.items()) or 'none'


def setup_lines(setup: RunSetup | None, summary: dict[str, Any]) -> list[str]:
    """The ``## Set-up`` section of ``report.md`` (markdown lines) for a :class:`RunSetup`."""
    lines = ['## Set-up', '']
    if setup is None:
        return lines + ['The run holds no scenario that resolves: its set-up is unknown.', '']
    plant, free, contact = setup.plant, setup.free, setup.contact
    span = summary.get('data_span_s') or [math.nan, math.nan]
    delay = free['control.delay_steps']
    rows = [
        ('scenario', setup.scenario),
        ('duration', f'{setup.duration_s:g} s simulated (data {span[0]:.3f} to {span[1]:.3f} s)'),
        ('wall', (f'x_wall = {plant["wall.position"]:g} m, k_e = {plant["wall.stiffness"]:g} N/m'
                  f', c_e = {plant["wall.damping"]:g} N s/m'
                  + ('' if plant['wall.enabled'] else ', disabled'))),
        ('link', f'{plant["plant.modes"]} plant modes, design model {free["design.modes"]} '
                 f'modes; tip starts at {plant["initial.tip_position"]:g} m'),
        ('plant.step', f'{plant["plant.step"]:g} s'),
        ('control.period', f'{free["control.period"]:g} s'),
        ('command delay', f'control.delay_steps = {delay}' + (
            ' (applied one control period late, the law on its one-step prediction)' if delay
            else ' (applied at the instant it is computed)')),
    ]
    rows += _gain_rows('free', free, setup.free_poles, setup.explicit_poles('free'))
    rows.append(('free x_d', setup.free_desired))
    if contact is not None:
        rows.append(('contact detection', setup.detection))
        rows += _gain_rows('contact', contact, setup.contact_poles,
                           setup.explicit_poles('contact'))
        rows.append(('contact x_d', setup.contact_desired))
    else:
        rows.append(('contact', 'no contact section: the gains never switch'))
    rows += [('validation', f'contact stiffness {list(free["validation.contact_stiffness"])} '
              f'N/m, strict: {free["validation.strict"]}'),
             ('--set', _assignments(setup.pinned)),
             ('--plant-set', _assignments(setup.simulated_plant))]
    lines += ['| | |', '|---|---|'] + [f'| {name} | {text} |' for name, text in rows] + ['']
    return lines


def _rate_text(envelope):
    rate, ci = envelope['decay_rate_per_s'], envelope['decay_rate_ci_per_s']
    if rate is None:
        return envelope['trend']
    return f'{envelope["trend"]}: {rate:.4g} ({ci[0]:.4g} to {ci[1]:.4g})'


def _verdict_lines(summary):
    lines = ['## Verdicts', '',
             f'- **{summary["stability"]}** ({summary["stability_reason"]})',
             f'- settled: **{summary["settled"]}** ({summary["settle"]["reason"]})', '',
             f'Envelope decay rate per signal [1/s], positive = decaying, with its '
             f'{CONFIDENCE:.0%} interval, over the second half of each phase '
             '(docs/analysis.md):', '']
    phases = summary.get('phases') or {}
    names = []
    for phase in phases.values():
        names += [n for n in phase['envelopes'] if n not in names]
    lines += ['| phase | span [s] | verdict | ' + ' | '.join(names) + ' |',
              '|---|---|---|' + '---|' * len(names)]
    for label, phase in phases.items():
        start, end = phase['span_s']
        cells = [_rate_text(phase['envelopes'][n]) if n in phase['envelopes'] else ''
                 for n in names]
        lines.append(f'| {label} | {start:.3f} to {end:.3f} | {phase["verdict"]} | '
                     + ' | '.join(cells) + ' |')
    return lines + ['']


def report_text(summary: dict[str, Any], claim_list: list[dict[str, Any]], figures: dict[str, Any],
                setup: RunSetup | None) -> str:
    """The text of ``report.md``: set-up, verdicts, claims, key numbers, figure links.

    Parameters
    ----------
    summary : dict
        From :func:`.metrics.summarize`.
    claim_list : list of dict
        From :func:`.claims.claims`.
    figures : dict
        stem -> path of the figures to link.
    setup : RunSetup or None
        :func:`.data.run_setup` of the run.
    """
    lines = [f'# Run report: {summary.get("scenario") or "unnamed run"}', '']
    lines += setup_lines(setup, summary)
    gaps = summary.get('data_gaps_s') or []
    if gaps:
        ranges = ', '.join(f'{start:.3f} to {end:.3f} s' for start, end in gaps)
        lines += [f'**Incomplete data: the verdicts below are on a bag with plant steps '
                  f'missing ({ranges}).**', '']
    lines += _verdict_lines(summary)
    lines += ['## Claims of the paper', '', '| claim | measured | verdict |', '|---|---|---|']
    for claim in claim_list:
        measured = claim['measured'].replace('|', '/')
        lines.append(f'| {claim["claim"]} | {measured} | **{claim["verdict"]}** |')
    keys = ('steps', 'duration_s', 'contact_time_s', 'contact_detected_time_s', 'separations',
            'final_penetration_m', 'predicted_penetration_m', 'penetration_relative_error',
            'final_force_n', 'predicted_force_n', 'force_relative_error', 'settled',
            'tracking_rms_m', 'q1_decay_rate_per_s', 'max_abs_command', 'stability')
    lines += ['', '## Key numbers', '', '| quantity | value |', '|---|---|']
    for key in keys:
        value = summary.get(key)
        text = format_number(value, digits=6) if isinstance(value, float) else str(value)
        lines.append(f'| {key} | {text} |')
    window = summary.get('final_window_data_s')
    lines += ['', 'Final values are means over the final window '
              + (f'{window[0]:.3f} to {window[1]:.3f} s' if window else '(no data)')
              + ' of the run. Predictions use K d/(K + k_e) and K k_e d/(K + k_e) with '
              'd = x_d - x_wall (docs/controller.md, section 9).',
              '', '## Figures', '']
    lines += [f'- [{stem}]({path.name})' for stem, path in figures.items()]
    return '\n'.join(lines) + '\n'


def tuned_comparison(run: RunData, summary: dict) -> dict | None:
    """Paper rule against the tuned design of a run on a tuned scenario.

    A scenario is tuned when its free gains set ``vibration.poles``. The same scenario with
    ``vibration.poles`` removed from both gain sets (the paper's rule -alpha_v zeta_i omega_i
    +/- j omega_i) and ``validation.contact_stiffness`` back at its default (the paper's
    design fails a 10,000 N/m check) is run by the batch engine for the run's duration, and
    both are reduced to the same numbers (:func:`.metrics.comparison_numbers`: separations,
    q_1 decay rate, max |u|, peak and final force, whether settled and stable). Plant
    ``--set`` overrides of the run are not repeated (the scenario's plant section is).

    Parameters
    ----------
    run : RunData
        The run of the tuned scenario.
    summary : dict
        Its :func:`summarize` result.

    Returns
    -------
    dict or None
        ``vibration_poles``, ``tuned`` and ``paper_rule`` numbers (``paper_rule`` holds
        ``error`` when its run failed); None when the run's scenario is not tuned.
    """
    from flexlink_impedance_controller.scenario.schema import scenario_from_dict

    scenario = run_scenario(run)
    poles = list(scenario.free_gains.get('vibration.poles') or ()) if scenario else []
    if scenario is None or poles in ([], [0.0]):
        return None
    document = dict(scenario.document)
    for phase in ('free', 'contact'):
        if isinstance(document.get(phase), dict) and document[phase].get('gains'):
            section = dict(document[phase])
            section['gains'] = {k: v for k, v in section['gains'].items()
                                if k not in ('vibration.poles', 'validation.contact_stiffness')}
            document[phase] = section
    document['duration'] = max(float(run.t[-1] - run.t[0]), 1e-3)
    paper = scenario_from_dict(document, source=f'{scenario.source} (paper rule)')
    result = {'vibration_poles': list(scenario.free_gains['vibration.poles']),
              'tuned': comparison_numbers(run, summary)}
    try:
        from flexlink_impedance_controller.runs.reference_engine import run_batch

        other = run_batch(paper).run
        result['paper_rule'] = comparison_numbers(other, summarize(other))
    except (ValueError, RuntimeError, ArithmeticError) as error:
        result['paper_rule'] = {'error': str(error)}
    return result


def _comparison_text(comparison):
    rows = (('separations after first contact', 'separations', '{}'),
            ('q_1 decay rate in contact [1/s]', 'q1_decay_rate_per_s', '{:.4g}'),
            ('max abs(u) [rad/s^2]', 'max_abs_command', '{:.4g}'),
            ('peak force [N]', 'peak_force_n', '{:.4g}'),
            ('final force [N]', 'final_force_n', '{:.6g}'),
            ('eqs. 69-71 force [N]', 'predicted_force_n', '{:.6g}'),
            ('force relative error', 'force_relative_error', '{:.2e}'),
            ('settled', 'settled', '{}'),
            ('stability', 'stability', '{}'))
    tuned, paper = comparison['tuned'], comparison['paper_rule']
    poles = comparison['vibration_poles']
    lines = ['', '## Paper rule against the tuned design', '',
             'Tuned vibration poles: ' + ', '.join(
                 f'{poles[i]:g} +/- {abs(poles[i + 1]):g}j' for i in range(0, len(poles), 2))
             + '; paper rule: -alpha_v zeta_i omega_i +/- j omega_i (same scenario without '
             'vibration.poles and with the default validation walls, batch engine, same '
             'duration).', '',
             '| quantity | paper rule | tuned |', '|---|---|---|']
    for label, key, spec in rows:
        def cell(numbers):
            value = numbers.get(key)
            if value is None:
                return numbers.get('error', 'n/a') if key == 'separations' else 'n/a'
            return spec.format(value)
        lines.append(f'| {label} | {cell(paper)} | {cell(tuned)} |')
    return lines


def write_report(run_dir: str | Path, run: RunData, summary: dict[str, Any],
                 claim_list: list[dict[str, Any]], comparison: Any = 'auto') -> dict[str, Path]:
    """Write ``report.md`` and the figures of one run (``summary.json`` has its own writer,
    :func:`flexlink_impedance_controller.runs.folder.write_summary`).

    Parameters
    ----------
    run_dir : str or path-like
        Output directory (created if missing).
    run : RunData
    summary : dict
        From :func:`.metrics.summarize`.
    claim_list : list of dict
        From :func:`.claims.claims`.
    comparison : 'auto', dict or None
        Paper rule against tuned design (:func:`tuned_comparison`): ``'auto'`` computes it
        when the run's scenario is tuned, None leaves it out.

    Returns
    -------
    dict
        name -> path of every file written.
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    if isinstance(comparison, str):
        if comparison != 'auto':
            raise ValueError(f"comparison must be 'auto', a dict or None, found {comparison!r}")
        comparison = tuned_comparison(run, summary)
    figures = write_figures(run_dir, {'': run}, '', '')
    paths = {'report': run_dir / 'report.md'}
    text = report_text(summary, claim_list, figures, run_setup(run))
    if comparison is not None:
        text += '\n'.join(_comparison_text(comparison)) + '\n'
    paths['report'].write_text(text)
    paths.update(figures)
    return paths


def _column_format(name, values):
    """printf format of a CSV column: integers as they are, seconds with 9 decimals (the
    nanosecond grid), everything else with 17 significant digits (round trip)."""
    if np.issubdtype(values.dtype, np.integer):
        return '%d'
    if name.endswith(' [s]'):
        return '%.9f'
    return '%.17g'


def write_csv(run_dir: str | Path, tables: dict[str, Any]) -> dict[str, Path]:
    """Write one CSV file per table, in full precision.

    Parameters
    ----------
    run_dir : str or path-like
    tables : dict
        file stem -> dict column header -> 1-D array; a header carries its unit (``x [m]``),
        and a 2-D array ``q [m kg^0.5]`` becomes ``q_1 [m kg^0.5]`` ... ``q_n [m kg^0.5]``.
        All columns of a table have the same length.

    Returns
    -------
    dict
        stem -> path written.

    Notes
    -----
    Integer columns (times in ns) are written as integers, columns in seconds with 9 decimals
    (exact on the nanosecond step grid), the others with 17 significant digits, which read
    back to the same double.
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    paths = {}
    for stem, columns in tables.items():
        names, arrays = [], []
        for name, values in columns.items():
            values = np.asarray(values)
            if not np.issubdtype(values.dtype, np.integer):
                values = values.astype(float)
            if values.ndim == 1:
                names.append(name)
                arrays.append(values)
            elif values.ndim == 2:
                base, _, unit = name.partition(' ')
                for i in range(values.shape[1]):
                    names.append(f'{base}_{i + 1}{" " + unit if unit else ""}')
                    arrays.append(values[:, i])
            else:
                raise ValueError(f'{stem}.{name}: expected a 1-D or 2-D array, found '
                                 f'{values.ndim}-D')
        lengths = {a.size for a in arrays}
        if len(lengths) > 1:
            raise ValueError(f'{stem}: columns have different lengths {sorted(lengths)}')
        path = run_dir / f'{stem}.csv'
        line = ','.join(_column_format(name, a) for name, a in zip(names, arrays)) + '\n'
        with open(path, 'w') as stream:
            stream.write(','.join(names) + '\n')
            stream.writelines(line % row for row in zip(*(a.tolist() for a in arrays)))
        paths[stem] = path
    return paths
