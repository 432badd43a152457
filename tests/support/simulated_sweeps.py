"""What the two halves of the simulated-sweep tests share: case (a), the small sweep and
its serial results (tests/unit/.../experiments/test_simulated_sweep.py runs it in the test
process, tests/system/test_simulated_sweep.py against worker processes and the CLI)."""

from pathlib import Path

from flexlink_impedance_controller.experiments.simulated_sweep import (
    parse_axis, read_results, run_simsweep, SimSweep)
from flexlink_impedance_controller.scenario.schema import Scenario

SCENARIO = Path(__file__).resolve().parents[2] / 'scenarios' / 'case_a.yaml'
#: Simulated duration of each point [s].
DURATION = 2.0


def small_sweep(scenario: Scenario) -> SimSweep:
    """2 x 2 points: a free-phase stiffness (one refused) and the wall stiffness."""
    axes = [parse_axis('impedance.stiffness=4:16'), parse_axis('wall.stiffness=100:400:log')]
    return SimSweep(scenario, axes, 4, DURATION)


def serial_results(sweep: SimSweep, folder: Path) -> dict:
    """``sweep`` computed in this process into ``folder``: index -> record."""
    computed, total = run_simsweep(sweep, folder, workers=1)
    assert computed == total == 4
    return read_results(folder)
