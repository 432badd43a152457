"""The scenario node against a plant started with other read-only parameters."""

from pathlib import Path
import subprocess

import yaml

from support.rosgraph import executable, RosGraph

REPO = Path(__file__).resolve().parents[2]


def test_read_only_plant_parameter_is_checked_not_set(tmp_path):
    document = yaml.safe_load((REPO / 'scenarios' / 'case_a.yaml').read_text())
    document['plant']['plant.modes'] = 3  # the plant below runs 4 modes
    scenario = tmp_path / 'three_modes.yaml'
    scenario.write_text(yaml.safe_dump(document))
    graph = RosGraph()
    try:
        graph.start('plant_node')
        graph.start('controller_node')
        result = subprocess.run([executable('scenario_node'), '--ros-args', '-p',
                                 f'scenario_file:={scenario}'], capture_output=True, text=True,
                                timeout=120)
    finally:
        graph.close()
    assert result.returncode == 1, result.stdout + result.stderr
    assert 'plant.modes is read-only on the plant: it is 4, the scenario needs 3' in \
        result.stdout + result.stderr
