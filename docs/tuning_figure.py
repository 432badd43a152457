"""Draw docs/images/tuning.png: the paper's rule against the tuned design, case (a).

Usage: python docs/tuning_figure.py TUNE_JSON [OUTPUT_PNG]

TUNE_JSON is the output of ``flexlink tune scenarios/case_a.yaml --json``. Four panels: contact
force and q_1 for the nominal plant, contact force with the plant alone perturbed (tip mass
+10 %, EI -10 %), and the trade-off front with the separations of its confirming runs.
"""

import json
from pathlib import Path
import sys

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from flexlink_impedance_controller.runs.reference_engine import run_batch
from flexlink_impedance_controller.scenario.schema import load_scenario
from flexlink_impedance_controller.experiments.tuner_confirm import run_plant_perturbed

SCENARIOS = Path(__file__).resolve().parent.parent / 'scenarios'
SOFT_PLANT = {'beam.tip_mass': 0.66 * 1.1, 'beam.youngs_modulus': 2.06e11 * 0.9}


def main(argv):
    """Draw the figure; return the exit code."""
    if len(argv) not in (2, 3):
        print(__doc__, file=sys.stderr)
        return 2
    data = json.loads(Path(argv[1]).read_text())
    output = Path(argv[2]) if len(argv) == 3 else \
        Path(__file__).resolve().parent / 'images' / 'tuning.png'
    paper = load_scenario(SCENARIOS / 'case_a.yaml')
    tuned = load_scenario(SCENARIOS / 'case_a_tuned.yaml')
    runs = {'paper rule': run_batch(paper, duration=40.0).run,
            'tuned': run_batch(tuned, duration=40.0).run}
    perturbed = {'paper rule': run_plant_perturbed(paper, SOFT_PLANT, duration=40.0)[0],
                 'tuned': run_plant_perturbed(tuned, SOFT_PLANT, duration=40.0)[0]}
    figure = Figure(figsize=(12.0, 8.0))
    FigureCanvasAgg(figure)
    axes = figure.subplots(2, 2)
    colours = {'paper rule': 'tab:red', 'tuned': 'tab:blue'}
    for label, run in runs.items():
        window = run.t <= 10.0
        axes[0, 0].plot(run.t[window], run.force[window], color=colours[label], label=label,
                        lw=0.8)
        axes[0, 1].plot(run.t[window], run.q[window, 0], color=colours[label], label=label,
                        lw=0.8)
    for label, run in perturbed.items():
        axes[1, 0].plot(run.t, run.force, color=colours[label], label=label, lw=0.6)
    axes[0, 0].set(title='Case (a), nominal plant: contact force', xlabel='t [s]',
                   ylabel='f [N]')
    axes[0, 1].set(title='Case (a), nominal plant: mode 1', xlabel='t [s]',
                   ylabel='q_1 [m kg^0.5]')
    axes[1, 0].set(title='Plant only: tip mass +10 %, EI -10 % (controller nominal)',
                   xlabel='t [s]', ylabel='f [N]', yscale='symlog')
    by_poles = {tuple(c['vibration_poles'] or ()): c for c in data['confirmation']}
    front = [(e['impedance_error_max'], e['margin_per_s'], by_poles[tuple(e['vibration_poles'])])
             for e in data['front'] if tuple(e['vibration_poles']) in by_poles]
    axis = axes[1, 1]
    axis.plot([f[0] for f in front], [f[1] for f in front], 'o-', color='tab:blue',
              label='trade-off front')
    for error, margin, confirmation in front:
        runs_a = next(iter(confirmation['runs'].values()))
        axis.annotate(f'{runs_a["nominal"].get("separations")}/'
                      f'{runs_a.get("plant_only", {}).get("separations")}',
                      (error, margin), textcoords='offset points', xytext=(4, -12))
    axis.plot([data['impedance_error_max']], [data['margin_per_s']], 's', color='k',
              label='chosen (bound 1.3)')
    chosen = next(iter(by_poles[tuple(data['vibration_poles'])]['runs'].values()))
    axis.annotate(f'{chosen["nominal"].get("separations")}/'
                  f'{chosen.get("plant_only", {}).get("separations")}',
                  (data['impedance_error_max'], data['margin_per_s']),
                  textcoords='offset points', xytext=(-26, 4))
    axis.axhline(0.1, color='grey', lw=0.6, ls='--')
    axis.set(title='Trade-off (labels: separations, nominal / plant only)',
             xlabel='max relative impedance error over (0, 15] rad/s',
             ylabel='worst-case margin [1/s]')
    for axis in axes.flat:
        axis.grid(True, lw=0.3)
        axis.legend(fontsize=8)
    figure.tight_layout()
    output.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(output, dpi=90)
    print(output)
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv))
