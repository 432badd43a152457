"""The wire codec against rclpy's serialization, both ways, bit for bit (property tests).

Writers: the bytes of ``codec.write_<topic>`` deserialize (``deserialize_message``) to the
message ``contract.build_<topic>`` builds, field by field and bit for bit, and equal
``serialize_message`` of that message on every byte except alignment padding, which the codec
writes as zero. Readers: for messages drawn near and far from the contract's layout (other
names, frames, sequence lengths, stamps, any float bits, trailing bytes, truncated buffers),
``codec.read_<topic>`` returns what ``contract.read_<topic>`` returns for the deserialized
message, or refuses it with the same error type.
"""

import math
import struct

import pytest
from hypothesis import given, settings, strategies as st

pytest.importorskip('rclpy')

from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402

from flexlink_msgs_py import contract  # noqa: E402
from flexlink_msgs_py.ros import codec  # noqa: E402

PROPERTY = settings(max_examples=150, deadline=None, derandomize=True)

#: Any float64, by its bits: NaNs with payloads, infinities, signed zeros, subnormals.
any_float = st.integers(0, 2 ** 64 - 1).map(lambda bits: struct.unpack('<d',
                                                                       struct.pack('<Q', bits))[0])
#: A stamp the contract writes: 0 to the largest builtin_interfaces/Time.
stamps = st.one_of(st.integers(0, 10 ** 12), st.integers(0, (2 ** 31 - 1) * 10 ** 9 + 999_999_999))
#: A joint or frame name: any text without NUL (CDR strings end with one).
names = st.text(st.characters(blacklist_characters='\0', blacklist_categories=('Cs',)),
                max_size=12)


def canonical(value):
    """Floats by their bits (so NaN equals NaN of the same payload), containers recursively."""
    if isinstance(value, float):
        return ('f', struct.pack('<d', value))
    if isinstance(value, (list, tuple)):
        return tuple(canonical(v) for v in value)
    if isinstance(value, dict):
        return {k: canonical(v) for k, v in value.items()}
    if hasattr(value, 'tolist'):  # array.array, numpy
        return canonical(list(value))
    if hasattr(value, 'get_fields_and_field_types'):  # a ROS message
        return {name: canonical(getattr(value, name))
                for name in value.get_fields_and_field_types()}
    return value


def same_bytes_but_padding(written, serialized):
    """``written`` is ``serialized`` cut after the last field (rclpy leaves a few bytes of its
    buffer after it), equal on every byte where ``written`` is not zero (padding)."""
    assert len(written) <= len(serialized)
    differ = [i for i, (a, b) in enumerate(zip(written, serialized)) if a != b]
    assert all(written[i] == 0 for i in differ), differ


def check_writer(written, built, topic):
    decoded = deserialize_message(written, topic.python_class)
    assert canonical(decoded) == canonical(built)
    same_bytes_but_padding(written, serialize_message(built))
    assert written[:4] == codec.CDR_LE


# --- writers ------------------------------------------------------------------------------------

@PROPERTY
@given(stamps, any_float, any_float, any_float)
def test_joint_states_writer(t_ns, theta, theta_dot, tau):
    check_writer(codec.write_joint_states(t_ns, theta, theta_dot, tau),
                 contract.build_joint_states(t_ns, theta, theta_dot, tau), contract.JOINT_STATES)


@PROPERTY
@given(stamps, st.integers(0, 12).flatmap(
    lambda n: st.tuples(st.lists(any_float, min_size=n, max_size=n),
                        st.lists(any_float, min_size=n, max_size=n))))
def test_modal_states_writer_any_joint_count(t_ns, values):
    q, q_dot = values
    check_writer(codec.write_modal_states(t_ns, q, q_dot),
                 contract.build_modal_states(t_ns, q, q_dot), contract.MODAL_STATES)


@PROPERTY
@given(stamps, any_float, any_float)
def test_tip_state_writer(t_ns, x, x_dot):
    check_writer(codec.write_tip_state(t_ns, x, x_dot), contract.build_tip_state(t_ns, x, x_dot),
                 contract.TIP_STATE)


@PROPERTY
@given(stamps, st.lists(any_float, min_size=len(contract.CONTROLLER_STATE_FIELDS),
                        max_size=len(contract.CONTROLLER_STATE_FIELDS)))
def test_controller_state_writer(t_ns, values):
    state = dict(zip(contract.CONTROLLER_STATE_FIELDS, values))
    check_writer(codec.write_controller_state(t_ns, state),
                 contract.build_controller_state(t_ns, state), contract.CONTROLLER_STATE)


@PROPERTY
@given(stamps, any_float)
def test_wrench_command_and_clock_writers(t_ns, value):
    check_writer(codec.write_contact_wrench(t_ns, value),
                 contract.build_contact_wrench(t_ns, value), contract.CONTACT_WRENCH)
    check_writer(codec.write_command(t_ns, value), contract.build_command(t_ns, value),
                 contract.COMMAND)
    check_writer(codec.write_clock(t_ns), contract.build_clock(t_ns), contract.CLOCK)


@PROPERTY
@given(stamps, any_float, any_float, any_float)
def test_desired_tip_writer(t_ns, x_d, x_d_dot, x_d_ddot):
    check_writer(codec.write_desired_tip(t_ns, x_d, x_d_dot, x_d_ddot),
                 contract.build_desired_tip(t_ns, x_d, x_d_dot, x_d_ddot), contract.DESIRED_TIP)


@PROPERTY
@given(stamps, st.lists(names, max_size=5), st.lists(any_float, max_size=4),
       st.lists(any_float, max_size=4), st.lists(any_float, max_size=4), names)
def test_joint_state_writer_any_names_and_lengths(t_ns, joint_names, position, velocity, effort,
                                                  frame_id):
    from sensor_msgs.msg import JointState
    built = JointState()
    contract.ns_to_stamp(t_ns, built.header.stamp)
    built.header.frame_id = frame_id
    built.name, built.position, built.velocity, built.effort = joint_names, position, velocity, \
        effort
    check_writer(codec.write_joint_state(t_ns, joint_names, position, velocity, effort,
                                         frame_id), built, contract.JOINT_STATES)


def test_writers_refuse_what_the_contract_refuses():
    with pytest.raises(contract.ContractError, match='>= 0'):
        codec.write_command(-1, 0.0)
    with pytest.raises(contract.ContractError, match='>= 0'):
        contract.build_command(-1, 0.0)
    with pytest.raises(contract.ContractError, match='missing fields'):
        codec.write_controller_state(0, {'s': 1.0})


# --- readers ------------------------------------------------------------------------------------

def agree(read, contract_read, topic, data):
    """The codec's reader and the contract's reader of the deserialized bytes agree."""
    try:
        expected = ('ok', canonical(contract_read(deserialize_message(data, topic.python_class))))
    except RuntimeError:  # rclpy cannot deserialize the bytes
        expected = ('refused',)
    except contract.ContractError:
        expected = ('refused',)
    try:
        found = ('ok', canonical(read(data)))
    except contract.ContractError:
        found = ('refused',)
    assert found == expected


JOINT_STATE_READERS = [
    (codec.read_joint_states, contract.read_joint_states),
    (codec.read_modal_states, contract.read_modal_states),
    (codec.read_tip_state, contract.read_tip_state),
    (codec.read_controller_state, contract.read_controller_state)]


def sized(draw, n):
    """Floats of the length the contract needs (``n``), none, or any small length."""
    size = draw(st.one_of(st.just(n), st.just(0), st.integers(0, 3)))
    return draw(st.lists(any_float, min_size=size, max_size=size))


@st.composite
def near_miss(draw, joint_names):
    """``joint_names`` with one character of one name replaced (same lengths)."""
    joint_names = list(joint_names)
    if not joint_names:
        return joint_names
    i = draw(st.integers(0, len(joint_names) - 1))
    name = joint_names[i]
    if name:
        at = draw(st.integers(0, len(name) - 1))
        other = draw(st.characters(min_codepoint=33, max_codepoint=126).filter(
            lambda c: c != name[at]))
        joint_names[i] = name[:at] + other + name[at + 1:]
    return joint_names


@st.composite
def joint_state_messages(draw):
    from sensor_msgs.msg import JointState
    n_modes = draw(st.integers(0, 11))
    # The contract's shapes: names, and position, velocity and effort lengths.
    shapes = [([contract.HUB_JOINT], 1, 1, 1), ([contract.TIP_JOINT], 1, 1, 0),
              (contract.mode_names(n_modes), n_modes, n_modes, 0),
              (list(contract.CONTROLLER_STATE_FIELDS), 8, 0, 0)]
    contract_names, *contract_lengths = draw(st.sampled_from(shapes))
    msg = JointState()
    msg.header.stamp.sec = draw(st.integers(-2 ** 31, 2 ** 31 - 1))
    msg.header.stamp.nanosec = draw(st.integers(0, 2 ** 32 - 1))
    if draw(st.booleans()):  # exactly a contract shape (the readers' fast path)
        msg.name = contract_names
        msg.position, msg.velocity, msg.effort = (
            draw(st.lists(any_float, min_size=n, max_size=n)) for n in contract_lengths)
        return msg
    msg.name = draw(st.one_of(st.just(contract_names), near_miss(contract_names),
                              st.just(['mode_01']), st.lists(names, max_size=3)))
    n = len(msg.name)
    msg.header.frame_id = draw(st.one_of(st.just(''), names))
    msg.position = sized(draw, n)
    msg.velocity = sized(draw, n)
    msg.effort = sized(draw, 1)
    return msg


def serialized(msg, draw):
    """The message as bytes: rclpy's (with its padding and tail), or with bytes appended."""
    data = serialize_message(msg)
    return data + draw(st.binary(max_size=8))


@PROPERTY
@given(joint_state_messages(), st.data())
def test_joint_state_readers_read_any_joint_state_as_the_contract_does(msg, data):
    raw = serialized(msg, data.draw)
    for read, contract_read in JOINT_STATE_READERS:
        agree(read, contract_read, contract.JOINT_STATES, raw)


@PROPERTY
@given(joint_state_messages(), st.data())
def test_readers_refuse_truncated_and_damaged_bytes_as_rclpy_does(msg, data):
    raw = serialize_message(msg)
    # Anywhere, or within the last fields (rclpy's buffer has up to 8 bytes of tail).
    cut = data.draw(st.one_of(st.integers(0, len(raw)),
                              st.integers(max(len(raw) - 16, 0), len(raw))))
    at = data.draw(st.integers(0, max(len(raw) - 1, 0)))
    damaged = raw[:at] + bytes([raw[at] ^ data.draw(st.integers(1, 255))]) + raw[at + 1:]
    for candidate in (raw[:cut], damaged):
        for read, contract_read in JOINT_STATE_READERS:
            agree(read, contract_read, contract.JOINT_STATES, candidate)


@PROPERTY
@given(st.integers(-2 ** 31, 2 ** 31 - 1), st.integers(0, 2 ** 32 - 1),
       st.one_of(st.just(contract.WALL_FRAME), st.just(''), names),
       st.lists(any_float, min_size=6, max_size=6), st.data())
def test_wrench_and_command_readers(sec, nanosec, frame_id, values, data):
    from geometry_msgs.msg import AccelStamped, WrenchStamped
    wrench = WrenchStamped()
    command = AccelStamped()
    for msg in (wrench, command):
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
        msg.header.frame_id = frame_id
    for vector, three in ((wrench.wrench.force, values[:3]), (wrench.wrench.torque, values[3:]),
                          (command.accel.linear, values[:3]),
                          (command.accel.angular, values[3:])):
        vector.x, vector.y, vector.z = three
    agree(codec.read_contact_wrench, contract.read_contact_wrench, contract.CONTACT_WRENCH,
          serialized(wrench, data.draw))
    agree(codec.read_command, contract.read_command, contract.COMMAND,
          serialized(command, data.draw))


@st.composite
def trajectories(draw):
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
    msg = JointTrajectory()
    msg.header.stamp.sec = draw(st.integers(-2 ** 31, 2 ** 31 - 1))
    msg.header.stamp.nanosec = draw(st.integers(0, 2 ** 32 - 1))
    msg.header.frame_id = draw(st.one_of(st.just(''), names))
    msg.joint_names = draw(st.one_of(st.just([contract.TIP_JOINT]), st.lists(names, max_size=2)))
    for _ in range(draw(st.one_of(st.just(1), st.integers(0, 2)))):
        point = JointTrajectoryPoint()
        point.positions = sized(draw, 1)
        point.velocities = sized(draw, 1)
        point.accelerations = sized(draw, 1)
        point.effort = sized(draw, 0)
        point.time_from_start.sec = draw(st.integers(-2 ** 31, 2 ** 31 - 1))
        point.time_from_start.nanosec = draw(st.integers(0, 2 ** 32 - 1))
        msg.points.append(point)
    return msg


@PROPERTY
@given(trajectories(), st.data())
def test_desired_tip_reader(msg, data):
    agree(codec.read_desired_tip, contract.read_desired_tip, contract.DESIRED_TIP,
          serialized(msg, data.draw))


@PROPERTY
@given(st.integers(-2 ** 31, 2 ** 31 - 1), st.integers(0, 2 ** 32 - 1), st.data())
def test_clock_reader(sec, nanosec, data):
    from rosgraph_msgs.msg import Clock
    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = sec, nanosec
    agree(codec.read_clock, contract.read_clock, contract.CLOCK, serialized(msg, data.draw))


# --- the fast path is the one taken for the contract's own messages ----------------------------

@PROPERTY
@given(stamps, st.lists(any_float, min_size=8, max_size=8), st.integers(1, 6))
def test_contract_messages_are_read_without_deserializing(t_ns, values, n_modes):
    state = dict(zip(contract.CONTROLLER_STATE_FIELDS, values))
    q, q_dot = values[:n_modes], values[-n_modes:]
    # The modal reader learns the joint count from its first message of that count.
    codec.read_modal_states(codec.write_modal_states(t_ns, q, q_dot))
    real_fallback = codec._fallback
    try:
        codec._fallback = None  # any fallback now fails with a TypeError
        cases = [
            (codec.read_joint_states(codec.write_joint_states(t_ns, *values[:3])),
             (t_ns, *values[:3])),
            (codec.read_modal_states(codec.write_modal_states(t_ns, q, q_dot)),
             (t_ns, q, q_dot)),
            (codec.read_tip_state(codec.write_tip_state(t_ns, *values[:2])), (t_ns, *values[:2])),
            (codec.read_contact_wrench(codec.write_contact_wrench(t_ns, values[0])),
             (t_ns, values[0])),
            (codec.read_command(codec.write_command(t_ns, values[0])), (t_ns, values[0])),
            (codec.read_desired_tip(codec.write_desired_tip(t_ns, *values[:3])),
             (t_ns, *values[:3])),
            (codec.read_controller_state(codec.write_controller_state(t_ns, state)),
             (t_ns, state)),
            (codec.read_clock(codec.write_clock(t_ns)), t_ns)]
    finally:
        codec._fallback = real_fallback
    for found, expected in cases:
        assert canonical(found) == canonical(expected)


def test_a_message_laid_out_otherwise_is_read_through_rclpy(monkeypatch):
    calls = []
    real = codec._fallback

    def counted(data, topic, read):
        calls.append(topic.name)
        return real(data, topic, read)
    monkeypatch.setattr(codec, '_fallback', counted)
    from sensor_msgs.msg import JointState
    msg = contract.build_tip_state(5_000_000, 0.25, -1.0)
    msg.header.frame_id = 'base_link'  # not the contract's frame: another layout
    assert codec.read_tip_state(serialize_message(msg)) == (5_000_000, 0.25, -1.0)
    msg = contract.build_tip_state(5_000_000, 0.25, -1.0)
    msg.effort = [3.0]  # an effort the contract does not read
    assert codec.read_tip_state(serialize_message(msg)) == (5_000_000, 0.25, -1.0)
    wrong = JointState(name=['elbow'], position=[1.0], velocity=[2.0])
    with pytest.raises(contract.ContractError, match="expected name \\['tip'\\]"):
        codec.read_tip_state(serialize_message(wrong))
    with pytest.raises(contract.ContractError, match='no sensor_msgs/msg/JointState'):
        codec.read_tip_state(b'\x00\x01\x00\x00garbage')
    assert calls == ['tip_state'] * 4
    # A message object is read by the contract's reader directly.
    assert codec.read_tip_state(contract.build_tip_state(7, 1.0, 2.0)) == (7, 1.0, 2.0)
    assert math.isnan(codec.read_joint_states(serialize_message(
        JointState(name=['hub'], position=[1.0], velocity=[2.0])))[3])
