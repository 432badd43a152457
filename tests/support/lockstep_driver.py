"""The test's side of the lockstep: stand-ins for the controller and for the scenario.

A test that starts a plant node alone plays its controller (:class:`ControllerStandIn`); a test
that starts the plant and the controller plays the scenario (:class:`ScenarioStandIn`). Both
answer each state of the plant, identified by the stamp of ``contact_wrench`` (the last state
topic of a step), and keep what the graph publishes for the test's assertions.
"""

from typing import Callable, Dict, Iterable, List, Optional, Sequence, Tuple

from flexlink_msgs_py import contract
from flexlink_msgs_py.ros.qos import qos_profile

STEP_NS = 1_000_000

#: ``commands(k, t_ns)``: the (stamp, u) pairs to publish in answer to the state of step k.
CommandScript = Callable[[int, int], Iterable[Tuple[int, float]]]

#: ``desired(t_ns)``: (x_d [m], x_d' [m/s], x_d'' [m/s^2]) for the control instant t_ns.
DesiredTip = Callable[[int], Tuple[float, float, float]]


class ControllerStandIn:
    """Answers each new state of a plant node with scripted commands; collects its topics.

    Parameters
    ----------
    graph : rosgraph.RosGraph
        The test's graph (its node publishes and subscribes).
    commands : callable
        ``commands(k, t_ns) -> [(stamp_ns, u_rad_per_s2), ...]`` published in that order for
        the state of step ``k`` (stamp ``t_ns``); each state is answered once.
    limit : int, optional
        Answer only the states of steps ``0 .. limit - 1`` (None: all).
    answer : bool
        False: a command publisher exists but never speaks.
    topics : sequence of contract topics
        Collected in :attr:`messages` by name (default: the state topics).
    """

    def __init__(self, graph, commands: CommandScript, limit: Optional[int] = None,
                 answer: bool = True, topics: Sequence = contract.STATE_TOPICS) -> None:
        self.graph = graph
        self.commands = commands
        self.limit = limit
        self.answer = answer
        qos = qos_profile()
        self.messages: Dict[str, list] = {topic.name: [] for topic in topics}
        self.faults: List[dict] = []
        for topic in topics:
            graph.node.create_subscription(topic.python_class, topic.name,
                                           self._collector(topic), qos)
        if contract.PLANT_FAULTS not in topics:
            graph.node.create_subscription(contract.PLANT_FAULTS.python_class,
                                           contract.PLANT_FAULTS.name, self._on_faults, qos)
        self.publisher = graph.node.create_publisher(contract.COMMAND.python_class,
                                                     contract.COMMAND.name, qos)
        self.answered: set = set()

    def _on_faults(self, msg) -> None:
        self.faults.extend(contract.read_events(msg)[1])

    def _collector(self, topic):
        def collect(msg):
            self.messages[topic.name].append(msg)
            if topic is contract.PLANT_FAULTS:
                self._on_faults(msg)
            if topic is contract.CONTACT_WRENCH and self.answer:
                t_ns = contract.stamp_to_ns(msg.header.stamp)
                k = t_ns // STEP_NS
                if t_ns in self.answered or (self.limit is not None and k >= self.limit):
                    return
                self.answered.add(t_ns)
                for stamp, u in self.commands(k, t_ns):
                    self.publisher.publish(contract.build_command(stamp, u))
        return collect

    def first_by_stamp(self, name: str) -> dict:
        """The first message of topic ``name`` for each stamp."""
        seen: dict = {}
        for msg in self.messages[name]:
            seen.setdefault(contract.stamp_to_ns(msg.header.stamp), msg)
        return seen


class ScenarioStandIn:
    """Answers every state (a re-sent one too, as the scenario node does) with desired_tip.

    Records the stamps of the states in arrival order (:attr:`states`, re-sends included),
    the tip (:attr:`tip`: stamp -> (x [m], x' [m/s])), the commands (:attr:`commands`:
    stamp -> every u received for it) and the controller's state (:attr:`controller`).
    Set :attr:`hold_at` to a step to keep its state unanswered (:attr:`waiting` gets its
    stamp) until the test calls :meth:`answer`.

    Parameters
    ----------
    graph : rosgraph.RosGraph
    desired : callable
        ``desired(t_ns) -> (x_d, x_d', x_d'')``.
    steps : int, optional
        Answer no new state from this step on (None: all).
    """

    def __init__(self, graph, desired: DesiredTip, steps: Optional[int] = None) -> None:
        self.graph = graph
        self.desired = desired
        self.steps = steps
        qos = qos_profile()
        self.publisher = graph.node.create_publisher(contract.DESIRED_TIP.python_class,
                                                     contract.DESIRED_TIP.name, qos)
        self._subscriptions = [
            graph.node.create_subscription(contract.CONTACT_WRENCH.python_class,
                                           contract.CONTACT_WRENCH.name, self._on_state, qos),
            graph.node.create_subscription(contract.TIP_STATE.python_class,
                                           contract.TIP_STATE.name, self._on_tip, qos),
            graph.node.create_subscription(contract.COMMAND.python_class,
                                           contract.COMMAND.name, self._on_command, qos),
            graph.node.create_subscription(contract.CONTROLLER_STATE.python_class,
                                           contract.CONTROLLER_STATE.name,
                                           self._on_controller, qos)]
        self._connected = False
        self.hold_at: Optional[int] = None
        self.waiting: Optional[int] = None
        self.answered: set = set()
        self.states: List[int] = []
        self.tip: Dict[int, Tuple[float, float]] = {}
        self.commands: Dict[int, List[float]] = {}
        self.controller: Dict[int, dict] = {}

    def _on_state(self, msg) -> None:
        t_ns, _ = contract.read_contact_wrench(msg)
        self.states.append(t_ns)
        if t_ns in self.answered:
            # The plant sent the state again (a first message can be lost while the graph
            # connects, or it waits for a controller): answer again.
            self.publisher.publish(contract.build_desired_tip(t_ns, *self.desired(t_ns)))
            return
        step = t_ns // STEP_NS
        if self.steps is not None and step >= self.steps:
            return
        if not self.connected():
            return  # answered when the plant sends it again (lockstep.resend_period)
        if self.hold_at is not None and step == self.hold_at:
            self.waiting = t_ns
            return
        self.answer(t_ns)

    def connected(self) -> bool:
        """Whether every topic the stand-in records has a matched publisher, and its
        desired_tip a matched subscriber (then and from then on): before that the loop does
        not start, so that no step's message is published before the stand-in's reader for
        it is matched (a reliable, volatile writer does not send it to a later reader)."""
        self._connected = self._connected or (
            all(sub.get_publisher_count() >= 1 for sub in self._subscriptions)
            and self.publisher.get_subscription_count() >= 1)
        return self._connected

    def answer(self, t_ns: int) -> None:
        """Publish desired_tip for the state of stamp ``t_ns``."""
        self.answered.add(t_ns)
        self.publisher.publish(contract.build_desired_tip(t_ns, *self.desired(t_ns)))

    def _on_tip(self, msg) -> None:
        t_ns, x, x_dot = contract.read_tip_state(msg)
        self.tip[t_ns] = (x, x_dot)

    def _on_command(self, msg) -> None:
        t_ns, u = contract.read_command(msg)
        self.commands.setdefault(t_ns, []).append(u)

    def _on_controller(self, msg) -> None:
        t_ns, values = contract.read_controller_state(msg)
        self.controller[t_ns] = values

    def newest(self) -> int:
        """The newest stamp of a state received (-1: none yet)."""
        return max(self.states, default=-1)
