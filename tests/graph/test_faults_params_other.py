"""Fault: live parameter changes on a running scenario node and bag recorder.

Every parameter of both nodes is set live to a plausible value and to bad ones (wrong type,
NaN, infinities, negative, empty): each attempt is refused with a reason (a read-only
parameter says so), the old value is kept and the node keeps running. The scenario node waits
for the plant's and controller's services, which never come here; its parameter services
answer all the same.
"""

import math
from pathlib import Path

import pytest

from support.rosgraph import RosGraph

REPO = Path(__file__).resolve().parents[2]

BAD_FLOAT = ['text', True, [1.0], math.nan, math.inf, -math.inf, -1.0]
BAD_STR = [1.0, True, ['a'], '']


def candidates(tmp_path):
    """Per node: parameter -> (read_only, values to try)."""
    scenario = str(tmp_path / 'other.yaml')
    return {
        'scenario': {
            'scenario_file': (True, [scenario] + BAD_STR),
            'duration': (True, [1.0, 0.0] + BAD_FLOAT),
            'plant_node': (True, ['other_plant'] + BAD_STR),
            'controller_node': (True, ['other_controller'] + BAD_STR),
        },
        'bag_recorder': {
            'output': (True, [str(tmp_path / 'other_bag')] + BAD_STR),
            'storage': (True, ['sqlite3', 'zip'] + BAD_STR),
            'scenario_file': (True, [scenario] + BAD_STR),
            'split.period': (True, [0.5, 0.0] + BAD_FLOAT),
            'drain_period': (True, [0.01, 0.0, 0.5] + BAD_FLOAT),
            'nice': (True, [5, 0, -1, 20, 1.5, True, 'a']),
            # the one live parameter: only its bad values are refused
            'idle_timeout': (False, BAD_FLOAT),
        },
    }


@pytest.fixture
def graph(tmp_path):
    (tmp_path / 'other.yaml').write_text((REPO / 'scenarios' / 'case_b.yaml').read_text())
    graph = RosGraph('param_tester')
    graph.started = {
        'scenario': graph.start('scenario_node', '-p',
                                f'scenario_file:={REPO / "scenarios" / "case_a.yaml"}'),
        'bag_recorder': graph.start('bag_recorder', '-p', f'output:={tmp_path / "bag"}'),
    }
    yield graph
    graph.close()


def same(before, after):
    return all(a == b or (isinstance(a, float) and math.isnan(a) and math.isnan(b))
               for a, b in zip(before.values(), after.values())) and before.keys() == \
        after.keys()


@pytest.mark.parametrize('node', ['scenario', 'bag_recorder'])
def test_every_parameter_refused_or_read_only(graph, tmp_path, node):
    table = candidates(tmp_path)[node]
    names = sorted(table)
    before = graph.get_parameters(node, names)
    assert before['scenario_file'].endswith('case_a.yaml') if node == 'scenario' \
        else before['output'].endswith('bag')
    for name in names:
        read_only, values = table[name]
        for value in values:
            result, = graph.set_parameters(node, {name: value})
            assert not result.successful, (node, name, value)
            assert result.reason, (node, name, value)
            if read_only:
                assert 'read-only' in result.reason or 'read only' in result.reason, \
                    (name, result.reason)
            # the atomic service refuses the same way
            atomic = graph.set_parameters_atomically(node, {name: value})
            assert not atomic.successful and atomic.reason, (node, name, value)
    after = graph.get_parameters(node, names)
    assert same(before, after), (before, after)
    assert graph.started[node].poll() is None, f'{node} exited'


def test_recorder_idle_timeout_accepts_a_valid_value(graph):
    # The live parameter is not frozen: a valid value is taken (and the node goes on).
    result, = graph.set_parameters('bag_recorder', {'idle_timeout': 0.0})
    assert result.successful, result.reason
    assert graph.get_parameters('bag_recorder', ['idle_timeout'])['idle_timeout'] == 0.0
    assert graph.started['bag_recorder'].poll() is None
