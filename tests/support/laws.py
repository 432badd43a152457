"""Names the control-law tests share: the repository, case (a) and the example law."""

from pathlib import Path
import textwrap

from flexlink_impedance_controller.design.settings import CONTROLLER_NODE_SPECS

REPO = Path(__file__).resolve().parents[2]
CASE_A = REPO / 'scenarios' / 'case_a.yaml'
#: The example law of ``examples/flexlink_examples`` (importable after ``make venv``).
EXAMPLE = 'flexlink_examples.hub_impedance:HubImpedanceLaw'
#: The example's gains are refused against the validation walls (module docstring of the
#: example and docs/writing-a-controller.md): the runs accept them with a warning.
EXAMPLE_SETS = ['--set', f'controller.law={EXAMPLE}', '--set', 'validation.strict=false']
#: The controller's defaults.
DEFAULTS = {spec.name: spec.default for spec in CONTROLLER_NODE_SPECS}

BAD_LAWS = textwrap.dedent('''
    import math
    from flexlink_examples.hub_impedance import HubImpedanceLaw


    class NotALaw:
        pass


    class Incomplete(HubImpedanceLaw.__mro__[1]):
        parameters = HubImpedanceLaw.parameters


    class RaisesAtOnce(HubImpedanceLaw):
        def command(self, measurement, desired):
            raise RuntimeError('no model of this link')


    class NanAtOnce(HubImpedanceLaw):
        def command(self, measurement, desired):
            return math.nan


    class Flaky(HubImpedanceLaw):
        """Faults at calls 7 (NaN), 20 (raises) and 33 (inf) of every 50."""

        def __init__(self, design):
            super().__init__(design)
            self.calls = 0

        def command(self, measurement, desired):
            self.calls += 1
            phase = self.calls % 50
            if phase == 7:
                return math.nan
            if phase == 20:
                raise ValueError('lost the plot')
            if phase == 33:
                return math.inf
            return super().command(measurement, desired)
''')
