"""Fault: bad live parameter values on a running plant and controller.

Every parameter, set to a wrong type, NaN, infinity, a value below or above its range, is
refused with a reason and the old value kept. A property-based test throws random values at
the parameter services and checks that the node keeps running and never accepts a value that
breaks its rule (:func:`flexlink_msgs_py.params.validate_value` is the oracle).
"""

import math

from hypothesis import given, HealthCheck, settings, strategies as st
import pytest

from flexlink_impedance_controller.design.settings import CONTROLLER_NODE_SPECS
from flexlink_msgs_py.params import ParameterError, validate_value
from flexlink_plant.params import PLANT_SPECS

from support.rosgraph import RosGraph

NODES = {'flexlink_plant': ('plant_node', PLANT_SPECS),
         'impedance_controller': ('controller_node', CONTROLLER_NODE_SPECS)}


@pytest.fixture(scope='module')
def graph():
    graph = RosGraph('param_fuzzer')
    processes = {name: graph.start(exe) for name, (exe, _) in NODES.items()}
    graph.processes_by_node = processes
    yield graph
    graph.close()


def bad_values(spec):
    """Values that break ``spec``'s rule."""
    if spec.kind in (float, int):
        values = ['text', True, [1.0]]
        if spec.kind is float:
            values += [math.nan, math.inf, -math.inf]
        else:
            values += [1.5]
        if spec.low is not None:
            values.append(spec.kind(spec.low - 1))
        if spec.high is not None:
            values.append(spec.kind(spec.high + 1))
        return values
    if spec.kind is bool:
        return [1, 'true', 0.0]
    if spec.kind is str:
        return [1.0, 'no-such-choice'] if spec.choices else [1.0]
    return ['text', [math.nan], [math.inf]]


@pytest.mark.parametrize('node', sorted(NODES))
def test_every_parameter_refuses_bad_values(graph, node):
    specs = NODES[node][1]
    before = graph.get_parameters(node, [s.name for s in specs])
    for spec in specs:
        for value in bad_values(spec):
            result, = graph.set_parameters(node, {spec.name: value})
            assert not result.successful, (spec.name, value)
            assert result.reason, (spec.name, value)
    after = graph.get_parameters(node, [s.name for s in specs])
    assert after == before or all(
        a == b or (isinstance(a, float) and math.isnan(a) and math.isnan(b))
        for a, b in zip(after.values(), before.values()))
    assert graph.processes_by_node[node].poll() is None


LIVE = [(node, spec) for node, (_, specs) in sorted(NODES.items()) for spec in specs
        if not spec.read_only]

VALUES = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**6, 10**6),
                   st.booleans(), st.text(max_size=8),
                   st.lists(st.floats(allow_nan=True), min_size=1, max_size=3),
                   st.sampled_from([0.0, -0.0, 1e-9, 1e12, -1.0]))


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(choice=st.sampled_from(LIVE), value=VALUES)
def test_random_values_never_break_a_rule(graph, choice, value):
    node, spec = choice
    result, = graph.set_parameters(node, {spec.name: value})
    if result.successful:
        try:
            validate_value(spec, value)
        except ParameterError as error:
            pytest.fail(f'{node} accepted {spec.name} = {value!r}: {error}')
        now = graph.get_parameters(node, [spec.name])[spec.name]
        assert now == pytest.approx(value) or now == value
    else:
        assert result.reason
    assert graph.processes_by_node[node].poll() is None
