"""From a run's time series to the paper's figures, a summary and a claims report (no rclpy).

The input is a :class:`~.rundata.RunData` on the plant step grid (from a bag or from the batch
engine). The work is done in one module per job, re-exported here:

* :mod:`.rundata`: the run data type, the scenario context in its metadata and the run's
  set-up (:func:`run_setup`);
* :mod:`.verdicts`: the definitions, written once, of diverged, growing, limit cycle, stable,
  settled and the decay rate of each mode, with their named tolerances
  (``docs/analysis.md``);
* :mod:`.metrics`: :func:`summarize` reduces a run to the numbers the paper talks about and
  those verdicts, :func:`comparison_numbers` to the few that runs are compared by;
* :mod:`.claims`: :func:`claims` confronts them with the claims of the paper, each on the
  set-up it is about (``docs/analysis.md``, "Claims"), the paper's numbers as named constants;
* :mod:`.figures`: one PNG per quantity like the paper's figures 3-20, overlays;
* :mod:`.report`: ``report.md`` (:func:`write_report`) and CSV tables (:func:`write_csv`).
"""

from .claims import claims, STEADY_STATE_TOLERANCE, TRACKING_TOLERANCE, Verdict, VERDICTS
from .figures import FIGURE_QUANTITIES, write_overlay
from .metrics import comparison_numbers, summarize, TRACKING_SKIP_S, VIBRATION_WINDOW_S
from .report import tuned_comparison, write_csv, write_report
from .rundata import contact_setup, ContactSetup, run_columns, run_setup, RunData
from .verdicts import CONFIDENCE, FINAL_FRACTION, GROWTH_TOLERANCE_PER_S, \
    LIMIT_CYCLE_SEPARATIONS, SETTLE_TOLERANCE, Stability, Trend

__all__ = ['RunData', 'ContactSetup', 'contact_setup', 'run_setup', 'summarize',
           'comparison_numbers', 'claims', 'write_report',
           'tuned_comparison', 'write_overlay', 'write_csv', 'run_columns', 'FIGURE_QUANTITIES',
           'Verdict', 'VERDICTS', 'Stability', 'Trend', 'FINAL_FRACTION', 'SETTLE_TOLERANCE',
           'STEADY_STATE_TOLERANCE', 'TRACKING_SKIP_S', 'TRACKING_TOLERANCE',
           'VIBRATION_WINDOW_S', 'GROWTH_TOLERANCE_PER_S', 'CONFIDENCE',
           'LIMIT_CYCLE_SEPARATIONS']
