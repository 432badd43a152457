"""The wire codec of the per-step topics: their CDR bytes written and read without objects.

rclpy builds a Python message object for every message a subscription takes (about 30 us)
and serializes an object for every message a publisher sends; on the per-step path of the
graph that is much of a node's work (bench/README.md). This module writes and reads the
serialized bytes of the eight per-step topics of :mod:`~flexlink_msgs_py.contract`
(``joint_states``, ``modal_states``, ``tip_state``, ``contact_wrench``, ``clock``,
``command``, ``controller_state``, ``desired_tip``) directly:

Writers
    ``write_<topic>(t_ns, ...)`` takes the arguments of ``contract.build_<topic>`` and
    returns the CDR bytes of that message (``Publisher.publish`` accepts bytes). Each message
    shape has a template, the message serialized once by ``rclpy.serialization`` with its
    alignment padding set to zero and cut after its last field (the bytes Fast DDS puts on
    the wire for the object); a writer packs the stamp and the values into it with one
    ``struct`` call.
Readers
    ``read_<topic>(data)`` takes the bytes of a raw subscription (or a message object) and
    returns what ``contract.read_<topic>`` returns for that message. A reader relies on the
    layout of the contract's own messages: little-endian CDR with the plain encapsulation
    header, the frame id, names and sequence lengths the contract writes. It checks every
    byte of that layout that is neither a value it reads nor padding, then unpacks the
    values at their offsets. A message laid out in any other way (another frame id, other
    names or sequence lengths, big-endian CDR, a malformed buffer) goes to
    ``rclpy.serialization.deserialize_message`` and the contract's reader, so a message from
    any other publisher (a user's node, ``ros2 topic pub``, a bag player) is read exactly as
    the contract reads it, refusals (:class:`~flexlink_msgs_py.contract.ContractError`)
    included.

What goes on the wire stays the standard message: ``ros2 topic echo``, rosbag2 and the bag readers
see the messages they saw when the nodes published objects.
``tests/unit/flexlink_msgs_py/ros/test_codec.py`` draws values, stamps, joint counts and names and
checks writers and readers against ``serialize_message`` and ``deserialize_message`` both ways, bit
for bit.
"""

import struct
from typing import Any, Callable, Iterable, Mapping, Sequence, TypeVar

from flexlink_msgs_py import contract
from flexlink_msgs_py.contract import ContractError

__all__ = ['write_joint_states', 'write_modal_states', 'write_tip_state',
           'write_contact_wrench', 'write_clock', 'write_command', 'write_controller_state',
           'write_desired_tip', 'write_joint_state', 'read_joint_states', 'read_modal_states',
           'read_tip_state', 'read_contact_wrench', 'read_clock', 'read_command',
           'read_controller_state', 'read_desired_tip', 'prepare', 'Layout', 'CDR_LE']

#: Encapsulation header of little-endian plain CDR, options 0 (what rclpy and Fast DDS write).
CDR_LE = b'\x00\x01\x00\x00'

_NS = 1_000_000_000
#: Largest stamp a builtin_interfaces/Time holds (int32 seconds) [ns].
_MAX_NS = (2 ** 31 - 1) * _NS + _NS - 1

# Kinds of the bytes of a layout.
_PAD = 0  # alignment padding: zero when written, not read
_CONST = 1  # header, lengths, counts, strings: checked by a reader
_VALUE = 2  # a value written and read (stamp, floats)
_KEPT = 3  # a field the reader does not read (force.y, ...): the template's value when written


class Layout:
    """The byte layout of one message shape, and its template.

    A layout is declared field by field in CDR order (:meth:`values`, :meth:`count`,
    :meth:`string`, :meth:`doubles`, :meth:`kept`), then :meth:`seal` checks it against the
    bytes ``serialize_message`` gives for a message of that shape and takes them as the
    template. Values are written and read in groups (the stamp, a sequence of floats), in
    declaration order.
    """

    def __init__(self) -> None:
        self._bytes = bytearray(CDR_LE)
        self._kinds = bytearray([_CONST] * 4)
        self._groups: list[tuple[int, str]] = []  # (offset, struct format) of each group
        self.length: Any = None  # int once sealed
        self.template: Any = None  # bytes once sealed
        self.constants: list[bytes]
        self.pack: Callable[..., bytes]
        self.unpack: Callable[[Any], tuple[Any, ...]]

    def _align(self, size: int) -> None:
        pad = -(len(self._bytes) - 4) % size  # CDR aligns from the end of the header
        self._bytes += bytes(pad)
        self._kinds += bytes([_PAD]) * pad

    def _append(self, data: bytes, kind: int) -> None:
        self._bytes += data
        self._kinds += bytes([kind]) * len(data)

    def count(self, value: int) -> None:
        """A uint32 the layout fixes (a sequence length)."""
        self._align(4)
        self._append(struct.pack('<I', value), _CONST)

    def string(self, text: str) -> None:
        """A string the layout fixes (a frame id, a joint name)."""
        data = text.encode() + b'\0'
        self.count(len(data))
        self._append(data, _CONST)

    def values(self, fmt: str) -> None:
        """A group of values written and read: a ``struct`` format of one-letter fields."""
        if fmt:
            self._align(struct.calcsize('<' + fmt[0]))
        self._groups.append((len(self._bytes), fmt))
        self._append(bytes(struct.calcsize('<' + fmt)), _VALUE)

    def doubles(self, n: int) -> None:
        """A float64 sequence of ``n`` values (its length fixed, its values one group)."""
        self.count(n)
        self.values('d' * n)

    def kept(self, fmt: str) -> None:
        """Fields a reader skips; a writer writes the template's values (0 in the contract)."""
        self._align(struct.calcsize('<' + fmt[0]))
        self._append(bytes(struct.calcsize('<' + fmt)), _KEPT)

    def seal(self, serialized: bytes, sample: Sequence[float]) -> 'Layout':
        """Take ``serialized`` (``serialize_message`` of a message of this shape) as template.

        Parameters
        ----------
        serialized : bytes
            The message serialized by rclpy.
        sample : tuple
            Its values in group order (the stamp as seconds and nanoseconds): each must be
            found at the offset this layout gives it.

        Raises
        ------
        RuntimeError
            When rclpy's bytes do not have this layout (a bug, or another CDR version).
        """
        length = len(self._bytes)
        if len(serialized) < length or any(
                kind == _CONST and serialized[i] != self._bytes[i]
                for i, kind in enumerate(self._kinds)):
            raise RuntimeError(f'codec layout of {length} bytes does not match the '
                               f'{len(serialized)} bytes of rclpy serialization')
        self.length = length
        # Alignment padding zero, as Fast DDS writes it (rclpy leaves whatever the buffer held).
        self.template = bytes(b if kind != _PAD else 0
                              for b, kind in zip(serialized[:length], self._kinds))
        reader = ['<']
        end = 0
        for offset, fmt in self._groups:
            reader.append(f'{offset - end}x{fmt}')
            end = offset + struct.calcsize('<' + fmt)
        self._reader = struct.Struct(''.join(reader))
        found = self._reader.unpack_from(serialized)
        if [struct.pack('<d', float(v)) for v in found] != \
                [struct.pack('<d', float(v)) for v in sample]:
            raise RuntimeError('codec layout: rclpy placed the values elsewhere')
        writer = ['<']
        self.constants = []
        end = 0
        for offset, fmt in self._groups:
            self.constants.append(self.template[end:offset])
            writer.append(f'{offset - end}s{fmt}')
            end = offset + struct.calcsize('<' + fmt)
        self.constants.append(self.template[end:])
        writer.append(f'{length - end}s')
        self.pack = struct.Struct(''.join(writer)).pack
        self.unpack = self._reader.unpack_from
        self._mask = int.from_bytes(bytes(0xFF if kind == _CONST else 0
                                          for kind in self._kinds), 'little')
        self._expected = int.from_bytes(self.template, 'little') & self._mask
        return self

    def fits(self, data: bytes) -> bool:
        """True when ``data`` has this layout: length, header and every fixed byte."""
        return len(data) >= self.length and \
            int.from_bytes(data[:self.length], 'little') & self._mask == self._expected


# --- time -----------------------------------------------------------------------------------

def _stamp(t_ns: int) -> tuple[int, int]:
    if not 0 <= t_ns <= _MAX_NS:
        raise ContractError(f'simulated time must be >= 0 and fit a builtin_interfaces/Time, '
                            f'found {t_ns} ns')
    return divmod(int(t_ns), _NS)


#: Stamp of the samples the layouts are checked with: sec 1234, nanosec 567891011.
_SAMPLE_NS = 1_234_567_891_011


def _sample(n: int, base: float) -> list[float]:
    return [base + 0.125 * i for i in range(n)]


# --- layouts of the contract's shapes ---------------------------------------------------------

def _joint_state_layout(frame_id: str, names: Sequence[str], n_position: int, n_velocity: int,
                        n_effort: int) -> Layout:
    """Layout and template of a sensor_msgs/JointState of this shape."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    layout = Layout()
    layout.values('iI')
    layout.string(frame_id)
    layout.count(len(names))
    for name in names:
        layout.string(name)
    layout.doubles(n_position)
    layout.doubles(n_velocity)
    layout.doubles(n_effort)
    msg = JointState()
    contract.ns_to_stamp(_SAMPLE_NS, msg.header.stamp)
    msg.header.frame_id = frame_id
    msg.name = list(names)
    msg.position = _sample(n_position, 1.5)
    msg.velocity = _sample(n_velocity, 2.5)
    msg.effort = _sample(n_effort, 3.5)
    sec, nanosec = divmod(_SAMPLE_NS, _NS)
    sample = (sec, nanosec, *msg.position, *msg.velocity, *msg.effort)
    return layout.seal(serialize_message(msg), sample)


#: Shape key -> Layout, built once per process.
_SHAPES: dict[tuple[object, ...] | str, 'Layout'] = {}


def _joint_state(frame_id: str, names: Iterable[str], n_position: int, n_velocity: int,
                 n_effort: int) -> Layout:
    key = ('JointState', frame_id, tuple(names), n_position, n_velocity, n_effort)
    layout = _SHAPES.get(key)
    if layout is None:
        layout = _SHAPES[key] = _joint_state_layout(frame_id, tuple(names), n_position,
                                                    n_velocity, n_effort)
    return layout


def _shape(key: str) -> Layout:
    layout = _SHAPES.get(key)
    if layout is None:
        layout = _SHAPES[key] = _BUILDERS[key]()
    return layout


def _wrench_layout() -> Layout:
    from geometry_msgs.msg import WrenchStamped
    from rclpy.serialization import serialize_message
    layout = Layout()
    layout.values('iI')
    layout.string(contract.WALL_FRAME)
    layout.values('d')  # force.x
    layout.kept('dd')  # force.y, force.z
    layout.kept('ddd')  # torque
    msg = WrenchStamped()
    contract.ns_to_stamp(_SAMPLE_NS, msg.header.stamp)
    msg.header.frame_id = contract.WALL_FRAME
    msg.wrench.force.x = 1.5
    return layout.seal(serialize_message(msg), (*divmod(_SAMPLE_NS, _NS), 1.5))


def _command_layout() -> Layout:
    from geometry_msgs.msg import AccelStamped
    from rclpy.serialization import serialize_message
    layout = Layout()
    layout.values('iI')
    layout.string('')
    layout.kept('ddd')  # accel.linear
    layout.kept('dd')  # accel.angular.x, y
    layout.values('d')  # accel.angular.z
    msg = AccelStamped()
    contract.ns_to_stamp(_SAMPLE_NS, msg.header.stamp)
    msg.accel.angular.z = 1.5
    return layout.seal(serialize_message(msg), (*divmod(_SAMPLE_NS, _NS), 1.5))


def _desired_layout() -> Layout:
    from rclpy.serialization import serialize_message
    layout = Layout()
    layout.values('iI')
    layout.string('')
    layout.count(1)  # joint_names
    layout.string(contract.TIP_JOINT)
    layout.count(1)  # points
    layout.doubles(1)  # positions
    layout.doubles(1)  # velocities
    layout.doubles(1)  # accelerations
    layout.count(0)  # effort
    layout.kept('iI')  # time_from_start
    msg = contract.build_desired_tip(_SAMPLE_NS, 1.5, 2.5, 3.5)
    return layout.seal(serialize_message(msg), (*divmod(_SAMPLE_NS, _NS), 1.5, 2.5, 3.5))


def _clock_layout() -> Layout:
    from rclpy.serialization import serialize_message
    layout = Layout()
    layout.values('iI')
    return layout.seal(serialize_message(contract.build_clock(_SAMPLE_NS)),
                       divmod(_SAMPLE_NS, _NS))


_BUILDERS: dict[str, Callable[[], Layout]] = {
    'WrenchStamped': _wrench_layout, 'AccelStamped': _command_layout,
    'JointTrajectory': _desired_layout, 'Clock': _clock_layout}


# --- writers ----------------------------------------------------------------------------------

def write_joint_state(t_ns: int, names: Sequence[str], positions: Sequence[float],
                      velocities: Sequence[float], efforts: Sequence[float] = (),
                      frame_id: str = '') -> bytes:
    """CDR bytes of a sensor_msgs/JointState (any names and sequence lengths).

    Parameters
    ----------
    t_ns : int
        ``header.stamp`` [ns], >= 0.
    names : sequence of str
    positions, velocities, efforts : sequence of float
    frame_id : str
    """
    layout = _joint_state(frame_id, names, len(positions), len(velocities), len(efforts))
    c = layout.constants
    return layout.pack(c[0], *_stamp(t_ns), c[1], *positions, c[2], *velocities, c[3],
                       *efforts, c[4])


def write_joint_states(t_ns: int, theta: float, theta_dot: float, tau: float) -> bytes:
    """``joint_states`` bytes for one step (see ``contract.build_joint_states``)."""
    layout = _joint_state('', (contract.HUB_JOINT,), 1, 1, 1)
    c = layout.constants
    return layout.pack(c[0], *_stamp(t_ns), c[1], theta, c[2], theta_dot, c[3], tau, c[4])


def write_modal_states(t_ns: int, q: Sequence[float], q_dot: Sequence[float]) -> bytes:
    """``modal_states`` bytes for one step (see ``contract.build_modal_states``)."""
    n = len(q)
    layout = _SHAPES.get(('modal', n))
    if layout is None:
        layout = _SHAPES[('modal', n)] = _joint_state('', contract.mode_names(n), n, n, 0)
    if len(q_dot) != n:
        raise ContractError(f'{contract.MODAL_STATES.name}: {n} positions and {len(q_dot)} '
                            'velocities')
    c = layout.constants
    return layout.pack(c[0], *_stamp(t_ns), c[1], *q, c[2], *q_dot, c[3], c[4])


def write_tip_state(t_ns: int, x: float, x_dot: float) -> bytes:
    """``tip_state`` bytes for one step (see ``contract.build_tip_state``)."""
    layout = _joint_state('', (contract.TIP_JOINT,), 1, 1, 0)
    c = layout.constants
    return layout.pack(c[0], *_stamp(t_ns), c[1], x, c[2], x_dot, c[3], c[4])


def write_controller_state(t_ns: int, values: Mapping[str, float]) -> bytes:
    """``controller_state`` bytes from a dict keyed by ``CONTROLLER_STATE_FIELDS``."""
    fields = contract.CONTROLLER_STATE_FIELDS
    layout = _joint_state('', fields, len(fields), 0, 0)
    try:
        ordered = [values[k] for k in fields]
    except KeyError:
        raise ContractError('controller_state: missing fields '
                            f'{[k for k in fields if k not in values]}') from None
    c = layout.constants
    return layout.pack(c[0], *_stamp(t_ns), c[1], *ordered, c[2], c[3], c[4])


def write_contact_wrench(t_ns: int, force: float) -> bytes:
    """``contact_wrench`` bytes for one step (see ``contract.build_contact_wrench``)."""
    layout = _shape('WrenchStamped')
    c = layout.constants
    return layout.pack(c[0], *_stamp(t_ns), c[1], force, c[2])


def write_command(t_ns: int, u: float) -> bytes:
    """``command`` bytes answering the state stamped ``t_ns`` (``contract.build_command``)."""
    layout = _shape('AccelStamped')
    c = layout.constants
    return layout.pack(c[0], *_stamp(t_ns), c[1], u, c[2])


def write_desired_tip(t_ns: int, x_d: float, x_d_dot: float, x_d_ddot: float) -> bytes:
    """``desired_tip`` bytes for the step stamped ``t_ns`` (``contract.build_desired_tip``)."""
    layout = _shape('JointTrajectory')
    c = layout.constants
    return layout.pack(c[0], *_stamp(t_ns), c[1], x_d, c[2], x_d_dot, c[3], x_d_ddot, c[4])


def write_clock(t_ns: int) -> bytes:
    """``/clock`` bytes (see ``contract.build_clock``)."""
    layout = _shape('Clock')
    c = layout.constants
    return layout.pack(c[0], *_stamp(t_ns), c[1])


# --- readers ----------------------------------------------------------------------------------

_T = TypeVar('_T')


def _fallback(data: Any, topic: contract.Topic, read: Callable[[Any], _T]) -> _T:
    """The contract's reader of ``data`` deserialized by rclpy (or of a message object)."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        return read(data)
    from rclpy.serialization import deserialize_message
    try:
        msg = deserialize_message(bytes(data), topic.python_class)
    except RuntimeError as error:
        raise ContractError(f'{topic.name}: {len(data)} bytes that are no '
                            f'{topic.msgtype}: {error}') from None
    return read(msg)


def read_joint_states(data: Any) -> tuple[int, float, float, float]:
    """``(t_ns, theta [rad], theta_dot [rad/s], tau [N m])``, as ``contract.read_joint_states``."""
    layout = _joint_state('', (contract.HUB_JOINT,), 1, 1, 1)
    if isinstance(data, bytes) and layout.fits(data):
        sec, nanosec, theta, theta_dot, tau = layout.unpack(data)
        return sec * _NS + nanosec, theta, theta_dot, tau
    return _fallback(data, contract.JOINT_STATES, contract.read_joint_states)


class _ModalReader:
    """``read_modal_states``: the layout of the joint count last seen, rebuilt when it changes."""

    def __init__(self) -> None:
        self._n: int | None = None
        self._layout: Layout | None = None

    def __call__(self, data: Any) -> tuple[int, list[float], list[float]]:
        layout = self._layout
        if layout is not None and isinstance(data, bytes) and layout.fits(data):
            n = self._n
            values = layout.unpack(data)
            return (values[0] * _NS + values[1], list(values[2:2 + n]),  # type: ignore[operator]
                    list(values[2 + n:]))  # type: ignore[operator]  # n is set with the layout
        result = _fallback(data, contract.MODAL_STATES, contract.read_modal_states)
        n = len(result[1])
        if n != self._n:
            self._n = n
            self._layout = _joint_state('', contract.mode_names(n), n, n, 0)
        return result


read_modal_states = _ModalReader()
read_modal_states.__doc__ = ('``(t_ns, q list, q_dot list)``, as '
                             '``contract.read_modal_states``.')


def read_tip_state(data: Any) -> tuple[int, float, float]:
    """``(t_ns, x [m], x_dot [m/s])``, as ``contract.read_tip_state``."""
    layout = _joint_state('', (contract.TIP_JOINT,), 1, 1, 0)
    if isinstance(data, bytes) and layout.fits(data):
        sec, nanosec, x, x_dot = layout.unpack(data)
        return sec * _NS + nanosec, x, x_dot
    return _fallback(data, contract.TIP_STATE, contract.read_tip_state)


def read_controller_state(data: Any) -> tuple[int, dict[str, float]]:
    """``(t_ns, dict field -> value)``, as ``contract.read_controller_state``."""
    fields = contract.CONTROLLER_STATE_FIELDS
    layout = _joint_state('', fields, len(fields), 0, 0)
    if isinstance(data, bytes) and layout.fits(data):
        values = layout.unpack(data)
        return values[0] * _NS + values[1], dict(zip(fields, values[2:]))
    return _fallback(data, contract.CONTROLLER_STATE, contract.read_controller_state)


def read_contact_wrench(data: Any) -> tuple[int, float]:
    """``(t_ns, f [N])``, as ``contract.read_contact_wrench``."""
    layout = _shape('WrenchStamped')
    if isinstance(data, bytes) and layout.fits(data):
        sec, nanosec, force = layout.unpack(data)
        return sec * _NS + nanosec, force
    return _fallback(data, contract.CONTACT_WRENCH, contract.read_contact_wrench)


def read_command(data: Any) -> tuple[int, float]:
    """``(t_ns, u [rad/s^2])``, as ``contract.read_command``."""
    layout = _shape('AccelStamped')
    if isinstance(data, bytes) and layout.fits(data):
        sec, nanosec, u = layout.unpack(data)
        return sec * _NS + nanosec, u
    return _fallback(data, contract.COMMAND, contract.read_command)


def read_desired_tip(data: Any) -> tuple[int, float, float, float]:
    """``(t_ns, x_d [m], x_d_dot [m/s], x_d_ddot [m/s^2])``, as ``contract.read_desired_tip``."""
    layout = _shape('JointTrajectory')
    if isinstance(data, bytes) and layout.fits(data):
        sec, nanosec, x_d, x_d_dot, x_d_ddot = layout.unpack(data)
        return sec * _NS + nanosec, x_d, x_d_dot, x_d_ddot
    return _fallback(data, contract.DESIRED_TIP, contract.read_desired_tip)


def read_clock(data: Any) -> int:
    """``t_ns`` of a ``/clock`` message, as ``contract.read_clock``."""
    layout = _shape('Clock')
    if isinstance(data, bytes) and layout.fits(data):
        sec, nanosec = layout.unpack(data)
        t_ns: int = sec * _NS + nanosec
        return t_ns
    return _fallback(data, contract.CLOCK, contract.read_clock)


def prepare(n_modes: int | None = None) -> None:
    """Build every layout now (a few ms), not on a node's first message of each topic.

    Parameters
    ----------
    n_modes : int, optional
        Joint count of the ``modal_states`` the node expects (the reader adapts to any).
    """
    for key in _BUILDERS:
        _shape(key)
    _joint_state('', (contract.HUB_JOINT,), 1, 1, 1)
    _joint_state('', (contract.TIP_JOINT,), 1, 1, 0)
    _joint_state('', contract.CONTROLLER_STATE_FIELDS, len(contract.CONTROLLER_STATE_FIELDS),
                 0, 0)
    if n_modes is not None:
        zeros = [0.0] * n_modes
        read_modal_states(write_modal_states(0, zeros, zeros))
