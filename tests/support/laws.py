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


def own_parameter_scenario(free: str = '', contact: str = '') -> str:
    """A scenario (YAML text) reaching the wall at 0.6 s; ``free`` / ``contact``: more gain
    lines."""
    return ('name: own_parameter\n'
            'duration: 0.8\n'
            'plant:\n'
            '  wall.position: 0.1\n'
            'free:\n'
            '  gains:\n'
            '    validation.strict: false\n'
            + free
            + '  desired: {kind: ramp, start: 0.08, rate: 0.05}\n'
            'contact:\n'
            '  detect: {force_threshold: 0.05, debounce_steps: 3}\n'
            '  gains:\n'
            '    impedance.stiffness: 12.5\n'
            + contact
            + '  desired: {kind: constant, offset_from_wall: 0.02}\n')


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
