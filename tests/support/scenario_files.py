"""Scenario files for the tests: the repository's scenarios and a small valid scenario text."""

from pathlib import Path

from flexlink_impedance_controller.scenario.schema import load_scenario

#: The repository's scenario files.
SCENARIO_DIR = Path(__file__).resolve().parents[2] / 'scenarios'

#: A scenario every rule accepts; the tests of the rules change one line of it.
VALID = '''\
name: test
duration: 2.0
plant:
  wall.position: 0.16
  wall.stiffness: 100.0
free:
  gains:
    impedance.mass: 0.06
    impedance.stiffness: 16.0
  desired: {kind: ramp, start: 0.08, rate: 0.05}
contact:
  detect: {force_threshold: 0.05, debounce_steps: 3}
  gains:
    impedance.stiffness: 12.5
  desired: {kind: constant, offset_from_wall: 0.02}
'''


def write(tmp_path, text, name='scenario.yaml'):
    """``text`` written to ``tmp_path / name``; returns the path."""
    path = tmp_path / name
    path.write_text(text)
    return path


def tuned_poles(name):
    """A tuned scenario (``scenarios/<name>``) and its vibration poles, the same in both
    phases."""
    scenario = load_scenario(SCENARIO_DIR / name)
    poles = scenario.free_gains['vibration.poles']
    assert scenario.contact_gains['vibration.poles'] == poles
    return scenario, poles
