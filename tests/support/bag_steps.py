"""Plant steps written into a bag and read back by contract name, for the bag room's tests."""

from rclpy.serialization import serialize_message

from flexlink_msgs_py import contract
from flexlink_msgs_py.bag import io as bag

#: Simulated time between two plant steps [ns].
STEP_NS = 1_000_000
#: Chunk period of :func:`write_steps` [ns]: a new storage file every 50 steps.
PERIOD_NS = 50_000_000
#: The custom data every :func:`write_steps` bag carries.
CUSTOM = {'scenario_file': 'scenarios/contact.yaml', 'scenario_yaml': 'wall: {x: 0.3}\n'}


def steps(n):
    """``(topic, t_log_ns, raw)`` of ``n`` plant steps on four topics (distinct log times)."""
    out = []
    for k in range(n):
        t = k * STEP_NS
        for i, msg in enumerate((contract.build_joint_states(t, 0.1 * k, 1.0, 2.0),
                                 contract.build_tip_state(t, 0.01 * k, 0.5),
                                 contract.build_controller_state(
                                     t, {f: float(k) for f in contract.CONTROLLER_STATE_FIELDS}),
                                 contract.build_clock(t))):
            name = (contract.JOINT_STATES, contract.TIP_STATE, contract.CONTROLLER_STATE,
                    contract.CLOCK)[i].name
            out.append((name, 10_000 + 10 * len(out), serialize_message(msg)))
    return out


def write_steps(path, storage, messages, close=True):
    """A bag of ``messages`` (from :func:`steps`) in chunks of :data:`PERIOD_NS`; the writer."""
    writer = bag.open_writer(path, storage, CUSTOM, split_period_ns=PERIOD_NS)
    for topic, t_ns, data in messages:
        writer.write(topic, t_ns, data)
    if close:
        writer.close()
    return writer


def by_topic(messages):
    """``{topic: [(t_log_ns, raw), ...]}`` of ``(topic, t_log_ns, raw)`` messages."""
    out = {}
    for topic, t_ns, data in messages:
        out.setdefault(topic, []).append((t_ns, data))
    return out


def raw_by_contract_name(path):
    """Messages by contract name; every stored name is fully qualified in the root namespace."""
    stored = list(bag.iter_raw(path))
    assert all(topic == bag.fully_qualified(bag.contract_topic(topic).name)
               for topic, _, _, _ in stored)
    return by_topic((bag.contract_topic(topic).name, t_ns, data)
                    for topic, _, t_ns, data in stored)
