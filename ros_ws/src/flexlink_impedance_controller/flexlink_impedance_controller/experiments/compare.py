"""``flexlink compare``'s core: several control laws on one scenario, one report (no rclpy).

Each law runs the same scenario on the one parameter route (``--set controller.law=NAME`` on
top of the caller's own layers) through the batch engines of ``flexlink batch``
(:func:`~.engines.choose_engine`: the compiled engine where it covers the run, else the
reference engine, saying why). Every law's run is reduced by the project's own definitions:

- separations, max |u|, the steady-state force against eqs. 69-71 and the verdicts:
  :func:`~.metrics.summarize` (``docs/analysis.md``);
- the settling time: the simulated sweep's (:func:`.simulated_sweep._settling_time`, the first time
  after which the force stays within :data:`.simulated_sweep.SETTLE_BAND` of its final level);
- the realised free-motion impedance error: for the sliding-mode law the design check's
  (:func:`~.closed_loop.impedance_error_peak`, what ``flexlink design`` prints), for another
  law that gives a :class:`~.law_interface.LinearLaw` the same relative error
  ``|G - G_t| / |G_t|`` over ``(0, impedance.bandwidth]`` on its sampled loop
  (:func:`sampled_impedance_error`);
- stability: the spectral radius of the sampled loop free (free-phase gains) and against
  :data:`COMPARE_WALLS` (contact-phase gains), on the nominal plant and on the largest of the
  +/-10 % plant corners of ``flexlink tune`` (:func:`~.margins.plant_corners`, the design on
  the nominal plant): the design check's :class:`~.closed_loop.HeldLoop` for the sliding-mode
  law, :func:`~.law_interface.sampled_linear_loop` for a linear law, "not linear: not checked"
  otherwise.

:func:`write_report` writes the report folder (one overlay figure, ``compare.csv`` in full
precision with units in the headers, ``report.md``, ``compare.json``) into a temporary folder
beside the target and renames it into place: a report is complete or absent.
"""

from dataclasses import dataclass, field
import math
import os
from pathlib import Path
import shutil
from typing import Callable, Optional, Sequence

import numpy as np

from flexlink_msgs_py.errors import OutputError
from flexlink_plant.model import BeamParameters, ModalModel

from flexlink_impedance_controller.design.closed_loop import (
    HeldLoop, interleaved_plant, plant_hold)
from flexlink_impedance_controller.control.law_interface import (
    LawError, LinearLaw, load_law, sampled_linear_loop)
from flexlink_impedance_controller.runs.engines import choose_engine, Engine, EngineRun, run_engine
from flexlink_impedance_controller.experiments.defaults import DEFAULT_VARY
from flexlink_impedance_controller.experiments.margins import plant_corners
from flexlink_impedance_controller.analysis.metrics import summarize
from flexlink_impedance_controller.design.errors import DesignError
from flexlink_impedance_controller.runs.units import UNITS
from flexlink_impedance_controller.runs.folder import json_ready
from flexlink_impedance_controller.runs.parameters import resolve_run, RunParameters
from flexlink_impedance_controller.scenario.schema import load_scenario
from flexlink_impedance_controller.experiments.simulated_sweep import _settling_time, SETTLE_BAND
from flexlink_impedance_controller.design.surface import SurfaceDesign

__all__ = ['COMPARE_WALLS', 'LawRun', 'check_laws', 'resolve_laws', 'run_laws',
           'stability_of', 'sampled_impedance_error', 'sampled_force_response', 'table_rows',
           'write_report', 'default_output', 'check_report_output', 'NOT_LINEAR']

#: Walls the comparison checks every law against [N/m].
COMPARE_WALLS = (100.0, 1000.0, 10000.0)
#: What the stability and impedance cells say for a law with no linear form.
NOT_LINEAR = 'not linear: not checked'
#: Points of the log frequency grid of :func:`sampled_impedance_error` (as the design's).
IMPEDANCE_POINTS = 400


@dataclass
class LawRun:
    """One law's run of the comparison and what is measured on it.

    Attributes
    ----------
    law : str
        ``controller.law`` as given.
    parameters : RunParameters
    ran : EngineRun or None
        None when the plant stopped the run (``failure`` says why).
    summary : dict
        :func:`~.metrics.summarize` of the run (empty when it failed).
    settling_time_s : float or None
    impedance_error : float, str
        Largest relative realised impedance error [-], or why there is none.
    stability : dict
        Column header -> spectral radius [-] or a reason (:func:`stability_of`).
    failure : str
    """

    law: str
    parameters: RunParameters
    ran: Optional[EngineRun] = None
    summary: dict = field(default_factory=dict)
    settling_time_s: Optional[float] = None
    impedance_error: object = None
    stability: dict = field(default_factory=dict)
    failure: str = ''


def check_laws(laws: Sequence[str]) -> list:
    """The law classes of ``laws``; refuse fewer than two, a duplicate or an unusable one.

    Raises
    ------
    LawError
        One line naming the law and what is wrong.
    """
    laws = list(laws or ())
    if len(laws) < 2:
        raise LawError(f'--law given {len(laws)} time(s): compare needs at least 2 laws '
                       '(--law A --law B)')
    seen = set()
    for name in laws:
        if name in seen:
            raise LawError(f'--law {name!r} given twice: each law is compared once')
        seen.add(name)
    return [load_law(name) for name in laws]


def resolve_laws(scenario_path: str | Path, laws: Sequence[str], sets: Sequence[str] = (),
                 params_file: Optional[str] = None, duration: Optional[float] = None,
                 plant_sets: Sequence[str] = ()) -> list:
    """Every law's resolved run of the scenario, before anything runs.

    ``controller.law = NAME`` is added after ``sets``; a ``--set controller.law`` of the
    caller's is refused (the laws come from ``--law``).

    Returns
    -------
    list of (str, RunParameters)

    Raises
    ------
    LawError, ScenarioError, ParameterError, DesignError
        One line naming the law (or the file) and the rule.
    """
    check_laws(laws)
    for text in sets:
        if text.partition('=')[0].strip() == 'controller.law':
            raise LawError(f'--set {text} refused: the laws come from --law')
    scenario = load_scenario(scenario_path)
    resolved = []
    for name in laws:
        try:
            parameters = resolve_run(scenario, list(sets) + [f'controller.law={name}'],
                                     params_file, duration, plant_sets)
        except DesignError as error:
            raise DesignError(f'--law {name}: {error}') from None
        resolved.append((name, parameters))
    return resolved


def _contact_values(parameters):
    """The controller values in force after the scenario's switch at contact."""
    values = dict(parameters.controller)
    values.update(parameters.scenario.contact_gains)
    return values


def _radius(law, design, model, k_e, period, delay):
    """Spectral radius of the sampled loop of ``design`` closed with ``model`` against k_e."""
    if isinstance(design, SurfaceDesign):
        return HeldLoop(model, design.n_design, k_e, period).spectral_radius(design)
    linear = law.linear_form(design, model)
    if linear is None:
        return None
    phi = sampled_linear_loop(linear, model, k_e, period, delay)
    return float(np.max(np.abs(np.linalg.eigvals(phi)))) if phi.size else 0.0


def _design(law, values, model):
    """The law's design for ``values`` (its own check, contact instabilities not refused)."""
    return law.check(dict(values, **{'validation.strict': False}), model)


def stability_of(law_name: str, parameters: RunParameters,
                 walls: Sequence[float] = COMPARE_WALLS,
                 vary: Sequence[tuple[str, float]] = DEFAULT_VARY) -> dict:
    """Spectral radii of one law's sampled loops, nominal and worst plant corner.

    Free motion with the free-phase gains, each wall with the contact-phase gains; the law is
    designed on the nominal plant, the loop closed with the nominal plant and with every
    corner of :func:`~.margins.plant_corners` (``vary``).

    Returns
    -------
    dict
        Column header -> spectral radius [-] (float), or a reason (str): the contact gains
        refused, or :data:`NOT_LINEAR`.
    """
    law = load_law(law_name)
    values = parameters.controller
    n_plant = int(values['plant.modes'])
    nominal = ModalModel(BeamParameters.from_values(values), n_plant)
    corners = [ModalModel(BeamParameters.from_values(dict(values, **changes)), n_plant)
               for _, changes in plant_corners(values, vary)[1:]]
    period, delay = float(values['control.period']), int(values['control.delay_steps'])
    percent = ', '.join(f'{name} +/-{fraction:.0%}' for name, fraction in vary)
    out = {}
    loops = [('free', 0.0, values)] + [(f'k_e = {k:g} N/m', float(k), _contact_values(parameters))
                                       for k in walls]
    for label, k_e, gains in loops:
        nominal_key = f'spectral radius {label} [-]'
        corner_key = f'spectral radius {label}, worst of {percent} [-]'
        try:
            design = _design(law, gains, nominal)[0]
        except DesignError as error:
            out[nominal_key] = out[corner_key] = f'refused: {error}'
            continue
        radius = _radius(law, design, nominal, k_e, period, delay)
        if radius is None:
            out[nominal_key] = out[corner_key] = NOT_LINEAR
            continue
        out[nominal_key] = radius
        out[corner_key] = max(_radius(law, design, model, k_e, period, delay)
                              for model in corners)
    return out


def sampled_force_response(linear: LinearLaw, plant_model: ModalModel, period: float,
                           omegas: np.ndarray) -> np.ndarray:
    """G(e^{jwT}) of the free sampled loop from a tip force held over each period to x."""
    Ap, Bp, Bfp, Cx, _ = interleaved_plant(plant_model)
    size = Ap.shape[0]
    # The plant held over the period with the force as a second held input.
    from scipy.linalg import expm
    block = np.zeros((size + 2, size + 2))
    block[:size, :size] = Ap
    block[:size, size] = Bp
    block[:size, size + 1] = Bfp
    E = expm(block * period)
    Bf_d = E[:size, size + 1]
    phi = sampled_linear_loop(linear, plant_model, 0.0, period, 0)
    Ad, Bd = plant_hold(plant_model, 0.0, period)
    m = phi.shape[0] - size
    gamma = np.zeros(phi.shape[0])
    D_f = float(np.asarray(linear.D)[4])
    gamma[:size] = Bf_d + Bd * D_f  # the law measures the force and answers it
    if m:
        gamma[size:] = np.atleast_2d(linear.B)[:, 4]
    out_row = np.zeros(phi.shape[0])
    out_row[:size] = Cx
    z = np.exp(1j * np.asarray(omegas, dtype=float) * period)
    eye = np.eye(phi.shape[0])
    return np.array([out_row @ np.linalg.solve(zk * eye - phi, gamma) for zk in z])


def sampled_impedance_error(linear: LinearLaw, plant_model: ModalModel, values: dict) -> tuple:
    """Largest relative realised impedance error of a linear law's free sampled loop.

    ``max |G - G_t| / |G_t|`` over ``[1e-3 omega_0, omega_0]``, ``omega_0 =
    impedance.bandwidth``, with G the response of the tip to a tip force held over each
    period at ``z = exp(j w T)`` and ``G_t = -1 / (M (jw)^2 + C jw + K)`` the target; a log
    grid of :data:`IMPEDANCE_POINTS` points refined around the lightly damped loop poles
    (as :func:`~.closed_loop.impedance_error_peak` refines its grid).

    Returns
    -------
    (float, float)
        The error [-] and where it occurs [rad/s].
    """
    period = float(values['control.period'])
    omega0 = float(values['impedance.bandwidth'])
    grid = np.geomspace(1e-3 * omega0, omega0, IMPEDANCE_POINTS)
    phi = sampled_linear_loop(linear, plant_model, 0.0, period, 0)
    poles = np.log(np.linalg.eigvals(phi).astype(complex)) / period
    offsets = np.sinh(np.linspace(-4.0, 4.0, 81))
    extra = [abs(p.imag) + max(abs(p.real), 1e-9 * abs(p.imag)) * offsets for p in poles
             if 0.0 < abs(p.imag) <= omega0 * 1.5 and abs(p.real) < abs(p.imag)]
    omegas = np.concatenate([grid] + extra)
    omegas = np.unique(omegas[(omegas >= grid[0]) & (omegas <= omega0)])
    s = 1j * omegas
    target = -1.0 / (values['impedance.mass'] * s ** 2 + values['impedance.damping'] * s
                     + values['impedance.stiffness'])
    errors = np.abs(sampled_force_response(linear, plant_model, period, omegas) - target) \
        / np.abs(target)
    k = int(np.argmax(errors))
    return float(errors[k]), float(omegas[k])


def _impedance_error(law_name, parameters):
    """The realised impedance error of the free-phase gains [-], or why there is none."""
    law = load_law(law_name)
    values = parameters.controller
    model = ModalModel(BeamParameters.from_values(values), int(values['plant.modes']))
    design, analysis, _ = _design(law, values, model)
    if isinstance(design, SurfaceDesign):
        return float(analysis.impedance_error_max)
    if int(values['control.delay_steps']):
        return 'not computed with control.delay_steps = 1'
    linear = law.linear_form(design, model)
    if linear is None:
        return NOT_LINEAR
    return sampled_impedance_error(linear, model, values)[0]


def run_laws(resolved: list, engine: Engine = Engine.COMPILED,
             notice: Optional[Callable[[str], None]] = None) -> list:
    """Run every law's resolved scenario and measure it; return the :class:`LawRun` list."""
    from flexlink_plant.plant import PlantDiverged

    results = []
    for name, parameters in resolved:
        result = LawRun(name, parameters)
        used, fallback = choose_engine(parameters, engine, notice)
        try:
            result.ran = run_engine(parameters, used, fallback)
        except PlantDiverged as error:
            result.failure = f'plant stopped: {error}'
        if result.ran is not None:
            run = result.ran.result.run
            result.summary = summarize(run)
            result.settling_time_s = _settling_time(run.t, run.force)
        result.impedance_error = _impedance_error(name, parameters)
        result.stability = stability_of(name, parameters)
        results.append(result)
    return results


def table_rows(results: list) -> list:
    """One dict per law: column header (with its unit) -> value (number, text or None)."""
    rows = []
    for item in results:
        s = item.summary
        ran = item.ran
        row = {'law': item.law,
               'engine': '' if ran is None else ran.engine.value
               + (f' (fallback: {ran.fallback})' if ran.fallback else ''),
               'separations [-]': s.get('separations'),
               f'max |u| [{UNITS["u"]}]': s.get('max_abs_command'),
               'settling time [s]': item.settling_time_s,
               'final force [N]': s.get('final_force_n'),
               'predicted force (eqs. 69-71) [N]': s.get('predicted_force_n'),
               'force relative error [-]': s.get('force_relative_error'),
               'realised impedance error, free [-]': item.impedance_error}
        row.update(item.stability)
        row.update({'stability verdict': s.get('stability', item.failure),
                    'stability reason': s.get('stability_reason', item.failure),
                    'settled': s.get('settled'),
                    'end': item.failure or ran.result.reason})
        rows.append(row)
    return rows


def default_output(scenario_name: str) -> Path:
    """``runs/compare_<scenario>``, or the first free ``-2``, ``-3``, ... after it."""
    base = Path('runs') / f'compare_{scenario_name}'
    candidate, index = base, 1
    while candidate.exists():
        index += 1
        candidate = base.with_name(f'{base.name}-{index}')
    return candidate


def check_report_output(output: Optional[str]) -> None:
    """Refuse ``--output`` that exists (a report is never overwritten), before anything runs.

    Raises
    ------
    OutputError
    """
    if output is None:
        return
    target = Path(output)
    if target.exists() and not (target.is_dir() and not any(target.iterdir())):
        raise OutputError(f'--output {target}: exists; a report is never overwritten (give a '
                          'new folder)')


def _csv_cell(value):
    if value is None:
        return ''
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else 'nan'
    text = str(value)
    return '"' + text.replace('"', '""') + '"' if any(c in text for c in ',"\n') else text


def _md_cell(value):
    if value is None:
        return '-'
    if isinstance(value, bool):
        return 'yes' if value else 'no'
    if isinstance(value, float):
        return f'{value:.6g}'
    return str(value).replace('|', '\\|')


def _draw(folder, results, scenario_name):
    """The overlay figure: tip (x_d dashed, wall dotted), force, q_1 and u of every law."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from flexlink_impedance_controller.analysis.figures import with_gaps
    figure = Figure(figsize=(10.0, 11.0), layout='constrained')
    FigureCanvasAgg(figure)
    axes = figure.subplots(4, 1, sharex=True)
    panels = (('x', f'tip x [{UNITS["x"]}]', 'Tip position (x_d thin, wall dotted)'),
              ('force', f'contact force f [{UNITS["force"]}]', 'Contact force'),
              ('q_1', f'q_1 [{UNITS["q"]}]', 'Vibration mode I'),
              ('u', f'command u [{UNITS["u"]}] (symlog)', 'Hub acceleration command'))
    wall = None
    # A line style of its own per law: laws whose runs nearly coincide stay visible.
    styles = ('-', (0, (5, 2)), '-.', (0, (1, 1)), (0, (8, 2, 1, 2)))
    for index, item in enumerate(results):
        if item.ran is None:
            continue
        run = item.ran.result.run
        gaps = run.metadata.get('gaps', [])
        style = styles[index % len(styles)]
        for axis, (quantity, _, _) in zip(axes, panels):
            line, = axis.plot(*with_gaps(run.t, run.series(quantity), gaps), linewidth=1.2,
                              linestyle=style, label=item.law)
            if quantity == 'x':
                axis.plot(run.t, run.x_d, linewidth=0.6, alpha=0.6, color=line.get_color(),
                          label=f'x_d ({item.law})')
        wall = item.parameters.plant.get('wall.position') \
            if item.parameters.plant.get('wall.enabled', True) else None
    if wall is not None:
        axes[0].axhline(wall, color='k', linewidth=0.8, linestyle=':', label='wall')
    for axis, (_, label, title) in zip(axes, panels):
        axis.set_ylabel(label)
        axis.set_title(title)
        axis.grid(True, linewidth=0.3)
        axis.legend(fontsize='small', loc='best')
    axes[-1].set_yscale('symlog', linthresh=1.0)  # the impacts' spikes and the rest
    axes[-1].set_xlabel('t [s]')
    figure.suptitle(f'{scenario_name}: ' + ' vs '.join(
        r.law + ('' if r.ran is not None else ' (not drawn: its run failed)') for r in results),
        fontsize='large')
    path = folder / 'compare.png'
    figure.savefig(path, dpi=100)
    return path


def _report_text(results, rows, scenario_name, figure_name):
    headers = list(rows[0])
    lines = [f'# Comparison of control laws: {scenario_name}', '',
             f'Scenario `{results[0].parameters.scenario.source}`, '
             f'{results[0].parameters.scenario.duration_s:g} s simulated; laws: '
             + ', '.join(f'`{r.law}`' for r in results) + '.', '',
             f'![tip, force, q_1 and command of every law]({figure_name})', '',
             '## Table', '',
             'Definitions: separations, max |u|, the steady-state force (mean over the final '
             'window) against eqs. 69-71 and the verdicts as in `summary.json` '
             '(docs/analysis.md); settling time: the first time after which the force stays '
             f"within {SETTLE_BAND:.0%} of its final level (the simulated sweep's); realised "
             'impedance error: largest |G - G_t| / |G_t| over (0, impedance.bandwidth] of the '
             'free-motion loop with the free-phase gains; spectral radii of the sampled loop '
             '(< 1: stable), free with the free-phase gains, against each wall with the '
             'contact-phase gains, on the nominal plant and the worst of the plant corners '
             '(the law designed on the nominal plant). Full precision in `compare.csv`.', '']
    # The long table transposed: one row per quantity, one column per law.
    lines.append('| quantity | ' + ' | '.join(f'`{r["law"]}`' for r in rows) + ' |')
    lines.append('|---|' + '---|' * len(rows))
    for header in headers[1:]:
        lines.append(f'| {header} | ' + ' | '.join(_md_cell(r[header]) for r in rows) + ' |')
    lines += ['', '## Verdicts', '']
    for item in results:
        s = item.summary
        if not s:
            lines.append(f'- `{item.law}`: {item.failure}')
            continue
        settle = s.get('settle', {}).get('reason', '')
        lines.append(f'- `{item.law}`: {s["stability"]} ({s["stability_reason"]}); '
                     f'settled: {_md_cell(s["settled"])} ({settle})')
    return '\n'.join(lines) + '\n'


def write_report(target: str | Path, results: list) -> Path:
    """Write the report folder ``target`` whole (temporary folder, then a rename).

    Returns
    -------
    Path
        ``target``.

    Raises
    ------
    OutputError
        When ``target`` exists and is not an empty folder.
    """
    import json

    target = Path(target)
    check_report_output(str(target))
    target.parent.mkdir(parents=True, exist_ok=True)
    scenario_name = results[0].parameters.scenario.name
    temporary = target.with_name(f'.{target.name}.tmp-{os.getpid()}')
    if temporary.exists():
        shutil.rmtree(temporary)
    temporary.mkdir()
    try:
        rows = table_rows(results)
        figure = _draw(temporary, results, scenario_name)
        headers = list(rows[0])
        with open(temporary / 'compare.csv', 'w') as stream:
            stream.write(','.join(_csv_cell(h) for h in headers) + '\n')
            for row in rows:
                stream.write(','.join(_csv_cell(row[h]) for h in headers) + '\n')
        (temporary / 'report.md').write_text(_report_text(results, rows, scenario_name,
                                                          figure.name))
        document = {'scenario': scenario_name, 'rows': rows,
                    'summaries': {r.law: r.summary for r in results}}
        (temporary / 'compare.json').write_text(
            json.dumps(json_ready(document), indent=2, allow_nan=False) + '\n')
        if target.is_dir():
            target.rmdir()  # empty (checked): replaced by the complete report
        os.rename(temporary, target)
    except BaseException:
        shutil.rmtree(temporary, ignore_errors=True)
        raise
    return target
