"""Flow control: the plant never runs more than ``sync.recorder_window`` steps ahead of the bag
recorder, so a slow recorder slows the run instead of losing messages.

The test plays the controller (it answers every state at once) and a deliberately slow
recorder: it reports progress on ``recorder_progress`` only when it chooses to.
"""


from flexlink_msgs_py import contract
from flexlink_msgs_py.ros.qos import qos_profile


WINDOW = 10  # steps
STEP_NS = 1_000_000


def test_plant_waits_for_a_slow_recorder(graph):
    graph.start('plant_node', '-p', f'sync.recorder_window:={WINDOW}', '-p',
                'wall.enabled:=false')
    qos = qos_profile()
    node = graph.node
    commands = node.create_publisher(contract.COMMAND.python_class, contract.COMMAND.name, qos)
    progress = node.create_publisher(contract.RECORDER_PROGRESS.python_class,
                                     contract.RECORDER_PROGRESS.name, qos)
    stamps = []

    def on_state(msg):
        t_ns, _ = contract.read_contact_wrench(msg)
        if t_ns not in stamps:
            stamps.append(t_ns)
        commands.publish(contract.build_command(t_ns, 0.5))

    node.create_subscription(contract.CONTACT_WRENCH.python_class,
                             contract.CONTACT_WRENCH.name, on_state, qos)

    def report(t_ns):
        msg = contract.RECORDER_PROGRESS.python_class()
        contract.ns_to_stamp(t_ns, msg.stamp)
        msg.frame_id = '0'
        progress.publish(msg)

    # Before the recorder says it is ready, the plant does not start.
    graph.spin_until(lambda: False, 2.0)
    assert stamps == []
    for recorded in (0, 25, 60):
        limit = (recorded + WINDOW) * STEP_NS

        def reached():
            report(recorded * STEP_NS)  # as the recorder does, every tick
            return bool(stamps) and stamps[-1] >= limit
        assert graph.spin_until(reached, 60), stamps[-3:]
        # Give the plant every chance to run further: it must stay at the window's edge.
        graph.spin_until(lambda: report(recorded * STEP_NS) and False, 1.0)
        assert stamps[-1] == limit, (recorded, stamps[-1])
    assert stamps == [k * STEP_NS for k in range(len(stamps))]
