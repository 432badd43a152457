"""The report of one run: ``report.md`` with the claims and key numbers, and CSV tables (no rclpy).

For a run of a tuned scenario the report adds the paper's vibration-pole rule against the tuned
design (:func:`tuned_comparison`, one batch run of the untuned scenario).
"""

from pathlib import Path

import numpy as np

from .claims import format_number, vibration_text
from .figures import write_figures
from .metrics import comparison_numbers, summarize
from .rundata import RunData, run_scenario

__all__ = ['write_report', 'tuned_comparison', 'write_csv']


def _report_text(summary, claim_list, figures):
    lines = [f'# Run report: {summary.get("scenario") or "unnamed run"}', '']
    gaps = summary.get('data_gaps_s') or []
    if gaps:
        ranges = ', '.join(f'{start:.3f} to {end:.3f} s' for start, end in gaps)
        lines += [f'**Incomplete data: the verdicts below are on a bag with plant steps '
                  f'missing ({ranges}).**', '']
    lines += ['## Claims of the paper', '', '| claim | measured | verdict |', '|---|---|---|']
    for claim in claim_list:
        measured = claim['measured'].replace('|', '/')
        lines.append(f'| {claim["claim"]} | {measured} | **{claim["verdict"]}** |')
    keys = ('steps', 'duration_s', 'contact_time_s', 'contact_detected_time_s', 'separations',
            'final_penetration_m', 'predicted_penetration_m', 'penetration_relative_error',
            'final_force_n', 'predicted_force_n', 'force_relative_error', 'settled',
            'tracking_rms_m', 'max_abs_command', 'stable', 'stability_reason')
    lines += ['', '## Key numbers', '', '| quantity | value |', '|---|---|']
    for key in keys:
        value = summary.get(key)
        text = format_number(value, digits=6) if isinstance(value, float) else str(value)
        lines.append(f'| {key} | {text} |')
    decay = summary.get('vibration_decay')
    if decay:
        lines.append(f'| vibration_decay | {vibration_text(decay)} |')
    lines += ['', 'Final values are means over the last '
              f'{format_number(summary.get("final_window_s"), "s")} of the run. Predictions use '
              'K d/(K + k_e) and K k_e d/(K + k_e) with d = x_d - x_wall (docs/controller.md, '
              'section 9).',
              '', '## Figures', '']
    lines += [f'- [{stem}]({path.name})' for stem, path in figures.items()]
    return '\n'.join(lines) + '\n'


def tuned_comparison(run: RunData, summary: dict) -> dict:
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
    from .scenario import scenario_from_dict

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
        from .batch import run_batch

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
            ('stable', 'stable', '{}'))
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


def write_report(run_dir, run: RunData, summary: dict, claim_list: list,
                 comparison='auto') -> dict:
    """Write ``report.md`` and the figures of one run (``summary.json`` has its own writer,
    :func:`flexlink_impedance_controller.runfolder.write_summary`).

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
    text = _report_text(summary, claim_list, figures)
    if comparison is not None:
        text += '\n'.join(_comparison_text(comparison)) + '\n'
    paths['report'].write_text(text)
    paths.update(figures)
    return paths


def write_csv(run_dir, tables: dict) -> dict:
    """Write one CSV file per table.

    Parameters
    ----------
    run_dir : str or path-like
    tables : dict
        file stem -> dict column name -> 1-D array (2-D arrays become ``name_1..name_n``);
        all columns of a table have the same length.

    Returns
    -------
    dict
        stem -> path written.
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    paths = {}
    for stem, columns in tables.items():
        names, arrays = [], []
        for name, values in columns.items():
            values = np.asarray(values, dtype=float)
            if values.ndim == 1:
                names.append(name)
                arrays.append(values)
            elif values.ndim == 2:
                for i in range(values.shape[1]):
                    names.append(f'{name}_{i + 1}')
                    arrays.append(values[:, i])
            else:
                raise ValueError(f'{stem}.{name}: expected a 1-D or 2-D array, found '
                                 f'{values.ndim}-D')
        lengths = {a.size for a in arrays}
        if len(lengths) > 1:
            raise ValueError(f'{stem}: columns have different lengths {sorted(lengths)}')
        path = run_dir / f'{stem}.csv'
        data = np.column_stack(arrays) if arrays else np.empty((0, 0))
        np.savetxt(path, data, delimiter=',', header=','.join(names), comments='',
                   fmt='%.10g')
        paths[stem] = path
    return paths
