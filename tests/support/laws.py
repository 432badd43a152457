"""Names the control-law tests share: the repository, case (a) and the example law."""

from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
CASE_A = REPO / 'scenarios' / 'case_a.yaml'
#: The example law of ``examples/flexlink_examples`` (importable after ``make venv``).
EXAMPLE = 'flexlink_examples.hub_impedance:HubImpedanceLaw'
