"""The controller says what it waits for, once, and never answers on invented input."""

import signal


from flexlink_msgs_py import contract
from flexlink_msgs_py.ros.qos import qos_profile


def test_missing_input_is_logged_once_and_no_command_is_sent(graph, tmp_path):
    log = tmp_path / 'controller.log'
    process = graph.start('controller_node', log=log)
    node, qos = graph.node, qos_profile()
    publishers = {topic.name: node.create_publisher(topic.python_class, topic.name, qos)
                  for topic in contract.STATE_TOPICS}
    commands = []
    node.create_subscription(contract.COMMAND.python_class, contract.COMMAND.name,
                             commands.append, qos)

    def send_state(t_ns):
        publishers['joint_states'].publish(contract.build_joint_states(t_ns, 0.0889, 0, 0))
        publishers['modal_states'].publish(contract.build_modal_states(t_ns, [0.0] * 4,
                                                                       [0.0] * 4))
        publishers['tip_state'].publish(contract.build_tip_state(t_ns, 0.08, 0.0))
        publishers['contact_wrench'].publish(contract.build_contact_wrench(t_ns, 0.0))

    # The controller reads three of the four state topics (not joint_states).
    assert graph.spin_until(lambda: all(publishers[name].get_subscription_count() > 0
                                        for name in ('modal_states', 'tip_state',
                                                     'contact_wrench')), 30)
    assert publishers['joint_states'].get_subscription_count() == 0
    # The four state messages of step 0, again and again, but never a desired_tip.
    for _ in range(12):
        send_state(0)
        graph.spin_until(lambda: False, 0.5)
    assert commands == [], 'a command was sent without desired_tip'
    process.send_signal(signal.SIGINT)  # stop it so that its log is complete on disk
    process.wait(timeout=30)
    text = log.read_text()
    lines = [line for line in text.splitlines() if 'missing desired_tip' in line]
    assert len(lines) == 1, text
    assert 't = 0.000000 s' in lines[0] and 'no command is sent on invented input' in lines[0]
