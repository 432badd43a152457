"""The flexlink topic contract: names, types, QoS and field layout of every topic.

Every node and the bag analysis use this module, so a topic is named and laid out in exactly
one place. It does not import rclpy at module level: the analysis reads bags with rosbags,
whose message objects carry the same field names, and the ``read_*`` functions below accept
either kind (duck typing). The ``build_*`` functions need the ROS message classes and import
them lazily. On the per-step path the nodes write and read the serialized bytes with
:mod:`flexlink_msgs_py.ros.codec`, whose writers and readers agree with these bit for bit.

Topic names are relative so that a whole graph can be pushed into a namespace, except
``/clock``, which ROS requires to be absolute.

Topics
------
- ``joint_states`` (sensor_msgs/msg/JointState): name ["hub"]; position theta [rad],
  velocity theta' [rad/s], effort = hub torque tau [N m].
- ``modal_states`` (sensor_msgs/msg/JointState): name ["mode_1".."mode_N"]; position q_i,
  velocity q_i'.
- ``tip_state`` (sensor_msgs/msg/JointState): name ["tip"]; position x [m], velocity x' [m/s].
- ``contact_wrench`` (geometry_msgs/msg/WrenchStamped): frame "wall" (its +x points out of the
  wall); force.x = f >= 0 [N].
- ``command`` (geometry_msgs/msg/AccelStamped): accel.angular.z = u [rad/s^2]; header.stamp =
  stamp of the state it answers.
- ``desired_tip`` (trajectory_msgs/msg/JointTrajectory): joint "tip"; one point with x_d [m],
  x_d' [m/s], x_d'' [m/s^2]; header.stamp = the step whose command uses it (the scenario
  publishes it on the state of the step before: pipelined).
- ``controller_state`` (sensor_msgs/msg/JointState): names ``CONTROLLER_STATE_FIELDS``,
  values in ``position``.
- ``scenario_events`` (diagnostic_msgs/msg/DiagnosticArray): one status per switch, key-values
  ``EVENT_KEYS``.
- ``plant_faults`` (diagnostic_msgs/msg/DiagnosticArray): refused commands, late steps, stops.
- ``recorder_progress`` (std_msgs/msg/Header): stamp of the newest step recorded, frame_id =
  messages written.
- ``beam_marker`` (visualization_msgs/msg/MarkerArray): deflected link and wall, for RViz.
- ``/clock`` (rosgraph_msgs/msg/Clock): simulated time; the plant is the time source.

All state topics of one plant step carry the same ``header.stamp``: the simulated time of the
step, an integer number of nanoseconds ``k * step_ns``.
"""

from dataclasses import dataclass
from enum import Enum
from typing import Any, Iterable, Mapping, Sequence

__all__ = [
    'Topic', 'TOPICS', 'STATE_TOPICS', 'RECORDED_TOPICS',
    'JOINT_STATES', 'MODAL_STATES', 'TIP_STATE', 'CONTACT_WRENCH', 'COMMAND', 'DESIRED_TIP',
    'CONTROLLER_STATE', 'SCENARIO_EVENTS', 'PLANT_FAULTS', 'RECORDER_PROGRESS', 'BEAM_MARKER',
    'CLOCK', 'HUB_JOINT', 'TIP_JOINT', 'WALL_FRAME', 'WORLD_FRAME', 'CONTROLLER_STATE_FIELDS',
    'EVENT_KEYS', 'ScenarioEvent', 'PlantEvent', 'mode_names', 'stamp_to_ns', 'ns_to_stamp',
    'seconds_to_ns', 'read_joint_states', 'read_modal_states', 'read_tip_state',
    'read_contact_wrench', 'read_command', 'read_desired_tip', 'read_controller_state',
    'read_clock', 'read_events', 'build_joint_states', 'build_modal_states', 'build_tip_state',
    'build_contact_wrench', 'build_command', 'build_desired_tip', 'build_controller_state',
    'build_events', 'build_clock', 'ContractError', 'QOS_DEPTH', 'QOS_DESCRIPTION',
]


class ContractError(ValueError):
    """A message does not follow the topic contract."""


@dataclass(frozen=True)
class Topic:
    """One topic of the contract.

    Attributes
    ----------
    name : str
        Topic name (relative except ``/clock``).
    msgtype : str
        ROS type name, for example ``sensor_msgs/msg/JointState``.
    per_step : bool
        True when one message is published for every plant step.
    """

    name: str
    msgtype: str
    per_step: bool = True

    @property
    def python_class(self) -> Any:
        """The rclpy message class (imports the ROS message package)."""
        package, _, name = self.msgtype.split('/')
        module = __import__(f'{package}.msg', fromlist=[name])
        return getattr(module, name)


JOINT_STATES = Topic('joint_states', 'sensor_msgs/msg/JointState')
MODAL_STATES = Topic('modal_states', 'sensor_msgs/msg/JointState')
TIP_STATE = Topic('tip_state', 'sensor_msgs/msg/JointState')
CONTACT_WRENCH = Topic('contact_wrench', 'geometry_msgs/msg/WrenchStamped')
COMMAND = Topic('command', 'geometry_msgs/msg/AccelStamped')
DESIRED_TIP = Topic('desired_tip', 'trajectory_msgs/msg/JointTrajectory')
CONTROLLER_STATE = Topic('controller_state', 'sensor_msgs/msg/JointState')
SCENARIO_EVENTS = Topic('scenario_events', 'diagnostic_msgs/msg/DiagnosticArray', False)
PLANT_FAULTS = Topic('plant_faults', 'diagnostic_msgs/msg/DiagnosticArray', False)
RECORDER_PROGRESS = Topic('recorder_progress', 'std_msgs/msg/Header', False)
BEAM_MARKER = Topic('beam_marker', 'visualization_msgs/msg/MarkerArray', False)
#: Relative like every other topic: ``/clock`` in the root namespace (the ROS convention for
#: the time source), ``/<ns>/clock`` for a graph pushed into a namespace, so that graphs in
#: different namespaces of one domain never share a clock.
CLOCK = Topic('clock', 'rosgraph_msgs/msg/Clock')

#: The four state topics the plant publishes at every step (same stamp).
STATE_TOPICS = (JOINT_STATES, MODAL_STATES, TIP_STATE, CONTACT_WRENCH)
#: Every topic of the contract.
TOPICS = (JOINT_STATES, MODAL_STATES, TIP_STATE, CONTACT_WRENCH, COMMAND, DESIRED_TIP,
          CONTROLLER_STATE, SCENARIO_EVENTS, PLANT_FAULTS, RECORDER_PROGRESS, BEAM_MARKER, CLOCK)
#: What the bag recorder writes (its own progress topic excluded).
RECORDED_TOPICS = tuple(t for t in TOPICS if t is not RECORDER_PROGRESS)

HUB_JOINT = 'hub'
TIP_JOINT = 'tip'
WALL_FRAME = 'wall'
#: Frame of ``beam_marker``: the hub's, fixed (the RViz configuration's fixed frame).
WORLD_FRAME = 'world'

#: Layout of ``controller_state``: ``name`` holds these strings and ``position`` the values.
#: s [m/s or scaled], impedance_error M e'' + C e' + K e + f [N] estimated from the design
#: model, eta [N s], u [rad/s^2], gains_version (counts accepted designs, starting at 1),
#: contact_unstable (1.0 when the active design failed the contact check and was accepted
#: with a warning because validation.strict is false), e [m], x_d [m].
CONTROLLER_STATE_FIELDS = ('s', 'impedance_error', 'eta', 'u', 'gains_version',
                           'contact_unstable', 'e', 'x_d')

#: Keys of the key-value list of a ``scenario_events`` status.
EVENT_KEYS = ('time_s', 'what', 'accepted', 'reason')


class PlantEvent(str, Enum):
    """The names of the plant's ``plant_faults`` statuses other than the command faults.

    The command faults are :class:`flexlink_msgs_py.lockstep.CommandFault`.
    """

    #: The plant stopped: the state left ``state.max_abs`` or became non-finite.
    DIVERGED = 'diverged'
    #: Realtime: a control instant's command had not come by its tick (counted).
    LATE_COMMAND = 'late_command'
    #: Realtime: the timer's period statistics and the late-command count, at the end.
    REALTIME_STATS = 'realtime_stats'
    #: Realtime: measured at start, the timer does not hold ``plant.step`` on this machine.
    REALTIME_BUDGET = 'realtime_budget'


class ScenarioEvent(str, Enum):
    """The ``what`` of the ``scenario_events`` that nodes, engines and the analysis act on.

    The value is the text on the topic. Other events (the scenario's reports of the initial
    parameters) carry a free text ``what``.
    """

    #: The run is over: the plant, the controller and the recorder stop.
    END = 'end'
    #: The contact gains are set on the controller (accepted or refused).
    CONTACT_GAINS = 'contact_gains'
    #: The desired trajectory becomes the contact phase's constant x_d.
    CONTACT_DESIRED = 'contact_desired'


def mode_names(n_modes: int) -> list[str]:
    """Joint names of ``modal_states``: ``['mode_1', ..., 'mode_N']``."""
    return [f'mode_{i + 1}' for i in range(n_modes)]


# --- time -------------------------------------------------------------------------------------

def stamp_to_ns(stamp: Any) -> int:
    """builtin_interfaces/Time (``sec``, ``nanosec``) to integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(t_ns: int, stamp: Any) -> Any:
    """Write integer nanoseconds into a builtin_interfaces/Time object and return it."""
    if t_ns < 0:
        raise ContractError(f'simulated time must be >= 0, found {t_ns} ns')
    stamp.sec, stamp.nanosec = divmod(int(t_ns), 1_000_000_000)
    return stamp


def seconds_to_ns(seconds: float) -> int:
    """Float seconds to the nearest integer nanosecond."""
    return int(round(seconds * 1e9))


# --- reading (rclpy or rosbags messages) ------------------------------------------------------

def _single(msg: Any, topic: Topic, joint: str) -> None:
    names = list(msg.name)
    if names != [joint]:
        raise ContractError(f'{topic.name}: expected name [{joint!r}], found {names}')
    if len(msg.position) != 1 or len(msg.velocity) != 1:
        raise ContractError(f'{topic.name}: expected one position and one velocity, found '
                            f'{len(msg.position)} and {len(msg.velocity)}')


def read_joint_states(msg: Any) -> tuple[int, float, float, float]:
    """Return ``(t_ns, theta [rad], theta_dot [rad/s], tau [N m])``."""
    _single(msg, JOINT_STATES, HUB_JOINT)
    effort = float(msg.effort[0]) if len(msg.effort) else float('nan')
    return (stamp_to_ns(msg.header.stamp), float(msg.position[0]), float(msg.velocity[0]),
            effort)


_MODE_NAMES: dict[int, list[str]] = {}  # n -> mode_names(n), built once per size


def read_modal_states(msg: Any) -> tuple[int, list[float], list[float]]:
    """Return ``(t_ns, q list, q_dot list)``."""
    names = list(msg.name)
    expected = _MODE_NAMES.get(len(names))
    if expected is None:
        expected = _MODE_NAMES[len(names)] = mode_names(len(names))
    if names != expected:
        raise ContractError(f'{MODAL_STATES.name}: expected names mode_1..mode_N, found {names}')
    if len(msg.position) != len(names) or len(msg.velocity) != len(names):
        raise ContractError(f'{MODAL_STATES.name}: expected {len(names)} positions and '
                            f'velocities, found {len(msg.position)} and {len(msg.velocity)}')
    return stamp_to_ns(msg.header.stamp), [float(v) for v in msg.position], \
        [float(v) for v in msg.velocity]


def read_tip_state(msg: Any) -> tuple[int, float, float]:
    """Return ``(t_ns, x [m], x_dot [m/s])``."""
    _single(msg, TIP_STATE, TIP_JOINT)
    return stamp_to_ns(msg.header.stamp), float(msg.position[0]), float(msg.velocity[0])


def read_contact_wrench(msg: Any) -> tuple[int, float]:
    """Return ``(t_ns, f [N])``."""
    if msg.header.frame_id != WALL_FRAME:
        raise ContractError(f'{CONTACT_WRENCH.name}: expected frame {WALL_FRAME!r}, found '
                            f'{msg.header.frame_id!r}')
    return stamp_to_ns(msg.header.stamp), float(msg.wrench.force.x)


def read_command(msg: Any) -> tuple[int, float]:
    """Return ``(t_ns, u [rad/s^2])``."""
    return stamp_to_ns(msg.header.stamp), float(msg.accel.angular.z)


def read_desired_tip(msg: Any) -> tuple[int, float, float, float]:
    """Return ``(t_ns, x_d [m], x_d_dot [m/s], x_d_ddot [m/s^2])``."""
    if list(msg.joint_names) != [TIP_JOINT]:
        raise ContractError(f'{DESIRED_TIP.name}: expected joint_names [{TIP_JOINT!r}], found '
                            f'{list(msg.joint_names)}')
    if len(msg.points) != 1:
        raise ContractError(f'{DESIRED_TIP.name}: expected one point, found {len(msg.points)}')
    point = msg.points[0]
    if len(point.positions) != 1 or len(point.velocities) != 1 \
            or len(point.accelerations) != 1:
        raise ContractError(f'{DESIRED_TIP.name}: the point needs one position, velocity and '
                            'acceleration')
    return (stamp_to_ns(msg.header.stamp), float(point.positions[0]),
            float(point.velocities[0]), float(point.accelerations[0]))


def read_controller_state(msg: Any) -> tuple[int, dict[str, float]]:
    """Return ``(t_ns, dict field -> value)`` of a ``controller_state`` message."""
    if tuple(msg.name) != CONTROLLER_STATE_FIELDS:
        raise ContractError(f'{CONTROLLER_STATE.name}: expected names '
                            f'{list(CONTROLLER_STATE_FIELDS)}, found {list(msg.name)}')
    return stamp_to_ns(msg.header.stamp), dict(zip(CONTROLLER_STATE_FIELDS,
                                                   (float(v) for v in msg.position)))


def read_clock(msg: Any) -> int:
    """Return ``t_ns`` of a ``/clock`` message."""
    return stamp_to_ns(msg.clock)


def read_events(msg: Any) -> tuple[int, list[dict[str, Any]]]:
    """Return ``(t_ns, list of dicts)`` from a DiagnosticArray event message.

    Each dict has ``name``, ``level`` (0 OK, 1 WARN, 2 ERROR), ``message`` and the key-value
    pairs of the status.
    """
    events = []
    for status in msg.status:
        event = {'name': status.name, 'level': int.from_bytes(bytes(status.level), 'little')
                 if isinstance(status.level, (bytes, bytearray)) else int(status.level),
                 'message': status.message}
        event.update({kv.key: kv.value for kv in status.values})
        events.append(event)
    return stamp_to_ns(msg.header.stamp), events


# --- building (rclpy messages) ----------------------------------------------------------------

def _joint_state(t_ns: int, names: Iterable[str], positions: Iterable[float],
                 velocities: Iterable[float], efforts: Iterable[float] = ()) -> Any:
    from sensor_msgs.msg import JointState
    msg = JointState()
    ns_to_stamp(t_ns, msg.header.stamp)
    msg.name = list(names)
    msg.position = [float(v) for v in positions]
    msg.velocity = [float(v) for v in velocities]
    msg.effort = [float(v) for v in efforts]
    return msg


def build_joint_states(t_ns: int, theta: float, theta_dot: float, tau: float) -> Any:
    """``joint_states`` message for one step."""
    return _joint_state(t_ns, [HUB_JOINT], [theta], [theta_dot], [tau])


def build_modal_states(t_ns: int, q: Sequence[float], q_dot: Sequence[float]) -> Any:
    """``modal_states`` message for one step."""
    return _joint_state(t_ns, mode_names(len(q)), q, q_dot)


def build_tip_state(t_ns: int, x: float, x_dot: float) -> Any:
    """``tip_state`` message for one step."""
    return _joint_state(t_ns, [TIP_JOINT], [x], [x_dot])


def build_contact_wrench(t_ns: int, force: float) -> Any:
    """``contact_wrench`` message for one step."""
    from geometry_msgs.msg import WrenchStamped
    msg = WrenchStamped()
    ns_to_stamp(t_ns, msg.header.stamp)
    msg.header.frame_id = WALL_FRAME
    msg.wrench.force.x = float(force)
    return msg


def build_command(t_ns: int, u: float) -> Any:
    """``command`` message answering the state stamped ``t_ns``."""
    from geometry_msgs.msg import AccelStamped
    msg = AccelStamped()
    ns_to_stamp(t_ns, msg.header.stamp)
    msg.accel.angular.z = float(u)
    return msg


def build_desired_tip(t_ns: int, x_d: float, x_d_dot: float, x_d_ddot: float) -> Any:
    """``desired_tip`` message for the step stamped ``t_ns``."""
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
    msg = JointTrajectory()
    ns_to_stamp(t_ns, msg.header.stamp)
    msg.joint_names = [TIP_JOINT]
    point = JointTrajectoryPoint()
    point.positions = [float(x_d)]
    point.velocities = [float(x_d_dot)]
    point.accelerations = [float(x_d_ddot)]
    msg.points = [point]
    return msg


def build_controller_state(t_ns: int, values: Mapping[str, float]) -> Any:
    """``controller_state`` message from a dict keyed by ``CONTROLLER_STATE_FIELDS``."""
    missing = [k for k in CONTROLLER_STATE_FIELDS if k not in values]
    if missing:
        raise ContractError(f'controller_state: missing fields {missing}')
    return _joint_state(t_ns, CONTROLLER_STATE_FIELDS,
                        [values[k] for k in CONTROLLER_STATE_FIELDS], [])


def build_events(t_ns: int, events: Iterable[Mapping[str, Any]], hardware_id: str) -> Any:
    """DiagnosticArray with one status per event dict.

    Parameters
    ----------
    t_ns : int
        Stamp [ns].
    events : list of dict
        Each with ``name``, ``level`` (0, 1 or 2), ``message`` and any further string
        key-value pairs.
    hardware_id : str
        Name of the publishing node.
    """
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    msg = DiagnosticArray()
    ns_to_stamp(t_ns, msg.header.stamp)
    for event in events:
        status = DiagnosticStatus()
        status.level = bytes([int(event.get('level', 0))])
        status.name = str(event.get('name', 'event'))
        status.message = str(event.get('message', ''))
        status.hardware_id = hardware_id
        status.values = [KeyValue(key=str(k), value=str(v)) for k, v in event.items()
                         if k not in ('name', 'level', 'message')]
        msg.status.append(status)
    return msg


def build_clock(t_ns: int) -> Any:
    """``/clock`` message."""
    from rosgraph_msgs.msg import Clock
    msg = Clock()
    ns_to_stamp(t_ns, msg.clock)
    return msg


# --- QoS ----------------------------------------------------------------------------------------

#: History depth of every contract topic. Reliable delivery with this depth never drops a
#: message as long as no subscriber lags by more than this many messages; the plant's
#: ``sync.recorder_window`` keeps the topic furthest on in the bag within that bound (flow
#: control), and each other topic within it while it is less than ``QOS_DEPTH -
#: sync.recorder_window`` steps behind that one. The rclpy profile is built by
#: :func:`flexlink_msgs_py.ros.qos.qos_profile`.
QOS_DEPTH = 2000

#: The same profile written into bag metadata (``offered_qos_profiles``), as rosbag2 expects.
QOS_DESCRIPTION: dict[str, Any] = {'history': 'keep_last', 'depth': QOS_DEPTH,
                                   'reliability': 'reliable', 'durability': 'volatile'}
