"""The live view of ``flexlink watch`` (analysis/live_view.py) and the Foxglove layout.

The live view's decoding of the stream and the layout's panels, without a display.
"""

import json

import numpy as np

from flexlink_impedance_controller.analysis.live_view import layout_path, LiveView
from flexlink_msgs_py import contract


def test_the_layout_has_the_panels_on_the_contract_topics():
    layout = json.loads(layout_path().read_text())
    panels = layout['configById']
    paths = {p['value'] for panel in panels.values() for p in panel.get('paths', [])}
    assert paths == {'/tip_state.position[0]', '/desired_tip.points[0].positions[0]',
                     '/viewer/wall.position', '/contact_wrench.wrench.force.x',
                     '/command.accel.angular.z', '/modal_states.position[0]',
                     '/modal_states.position[1]'}
    topics = {f'/{t.name}' for t in contract.RECORDED_TOPICS} | {'/viewer/wall'}
    assert {path.split('.')[0] for path in paths} <= topics
    # plotted at their own stamps (the app's receive time is the newest server time it has:
    # a batch of messages shares one), except the wall, a JSON channel without a header
    methods = {p['value']: p['timestampMethod'] for panel in panels.values()
               for p in panel.get('paths', [])}
    assert {v for v, m in methods.items() if m == 'receiveTime'} == {'/viewer/wall.position'}
    assert set(methods.values()) == {'receiveTime', 'headerStamp'}
    three_d = [panel for key, panel in panels.items() if key.startswith('3D!')]
    assert len(three_d) == 1 and three_d[0]['topics'] == {'/beam_marker': {'visible': True}}
    assert three_d[0]['followTf'] == 'world'

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node['first']) + \
            leaves(node['second'])
    assert sorted(leaves(layout['layout'])) == sorted(panels)


def test_a_resent_stamp_is_one_sample_and_a_clock_going_back_starts_again():
    from rclpy.serialization import serialize_message

    def tip(t_ns, x):
        return contract.TIP_STATE.name, serialize_message(contract.build_tip_state(t_ns, x, 0.0))

    view = LiveView()
    # the plant resends its first state until the controller answers: the first one stays
    view.ingest([tip(0, 0.1), tip(0, 0.2), tip(0, 0.3), tip(1_000_000, 0.4), tip(2_000_000, 0.5)])
    t, x = view.arrays('tip')
    np.testing.assert_array_equal(t, [0.0, 0.001, 0.002])
    np.testing.assert_array_equal(x, [0.1, 0.4, 0.5])
    view.ingest([tip(1_000_000, 0.7), tip(2_000_000, 0.8)])  # a new run: the clock went back
    t, x = view.arrays('tip')
    np.testing.assert_array_equal(t, [0.001, 0.002])
    np.testing.assert_array_equal(x, [0.7, 0.8])
    assert (view.decoded, view.refused) == (7, 0)
