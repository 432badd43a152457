"""The lockstep protocol's ROS-free rules (no rclpy).

The plant, controller and scenario nodes and the batch engine run these classes, so the
protocol is written once and is tested without a graph
(``tests/unit/flexlink_msgs_py/test_lockstep.py``):

* :class:`SamplingGrid` says which plant steps are control instants: the controller
  computes at every whole multiple of ``control.period`` and the plant holds the command in
  between (``control.period`` must be a whole multiple of ``plant.step``).
* :class:`CommandGate` decides what the plant does with a command: apply it, hold the last
  valid one (non-finite or ``|u| > command.max_abs``), take no step on it (stale,
  duplicate or future stamp), or stop: a controller whose ``control.delay_steps`` differs
  from the plant's (:attr:`CommandFault.DELAY_MISMATCH`) can never close the loop. A fault
  that stops the plant is published at :data:`STOP_LEVEL`, and the scenario ends the run on
  it (exit 1) as on a diverged state.
* :class:`StepAssembler` collects the input messages of one stamp (the controller: four
  state messages and ``desired_tip``) and says which are missing.
* :class:`Responder` answers once per stamp and gives the same answer again when the state
  of that stamp is sent again (:class:`Reply`).
* :class:`FlowWindow` is the plant's flow control against the bag recorder
  (``sync.recorder_window``).
* :func:`judge_timer` says whether a realtime plant's timer holds ``plant.step``
  (:class:`TimerVerdict`).
"""

from dataclasses import dataclass
from enum import Enum
import math
from typing import Any, Iterable, Optional

import numpy as np
from numpy.typing import ArrayLike

from flexlink_msgs_py.params import ParameterError

__all__ = ['SamplingGrid', 'CommandGate', 'CommandFault', 'GateMode', 'GateDecision',
           'StepAssembler', 'Responder', 'Reply', 'FlowWindow', 'STOP_LEVEL', 'TimerVerdict',
           'judge_timer', 'TIMER_MEDIAN_TOLERANCE', 'TIMER_TAIL_PERIODS', 'TIMER_MIN_FACTOR']

#: ``plant_faults`` level of a fault after which the plant takes no further step (a diverged
#: state, a delay mismatch, a realtime clock that cannot be held): the scenario ends the run on
#: it with exit 1.
STOP_LEVEL = 2


def _to_ns(seconds: float, name: str) -> int:
    ns = int(round(seconds * 1e9))
    if abs(ns - seconds * 1e9) > 1e-3:
        raise ParameterError(f'{name} = {seconds!r} s refused: must be a whole number of '
                             'nanoseconds')
    return ns


@dataclass(frozen=True)
class SamplingGrid:
    """Plant steps and control instants.

    Attributes
    ----------
    step_ns : int
        Plant step [ns], > 0.
    period_ns : int
        Control period [ns], a whole multiple of ``step_ns``.
    """

    step_ns: int
    period_ns: int

    def __post_init__(self) -> None:
        for name in ('step_ns', 'period_ns'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int):
                raise TypeError(f'{name} must be an integer number of nanoseconds, found '
                                f'{type(value).__name__}')
            if value <= 0:
                raise ValueError(f'{name} must be > 0, found {value}')
        if self.period_ns % self.step_ns:
            raise ParameterError(
                f'control.period = {self.period_ns * 1e-9:g} s refused: must be a whole '
                f'multiple of plant.step = {self.step_ns * 1e-9:g} s (the controller '
                'computes at control instants, the plant holds the command between them)')

    @classmethod
    def from_seconds(cls, step_s: float, period_s: float) -> 'SamplingGrid':
        """Grid of ``plant.step`` and ``control.period`` given in seconds."""
        return cls(_to_ns(step_s, 'plant.step'), _to_ns(period_s, 'control.period'))

    @property
    def ratio(self) -> int:
        """Plant steps per control period."""
        return self.period_ns // self.step_ns

    def is_control_instant(self, t_ns: int) -> bool:
        """True when the state stamped ``t_ns`` [ns] needs a command."""
        return t_ns % self.period_ns == 0


class GateMode(str, Enum):
    """How the plant takes commands."""

    LOCKSTEP = 'lockstep'
    REALTIME = 'realtime'


class CommandFault(str, Enum):
    """Why a command was not applied as sent (the ``plant_faults`` names)."""

    NON_FINITE = 'non_finite_command'
    LIMIT = 'command_limit'
    STALE = 'stale_command'
    DUPLICATE = 'duplicate_command'
    FUTURE = 'future_command'
    #: The controller's ``control.delay_steps`` is not the plant's: the plant stops.
    DELAY_MISMATCH = 'delay_mismatch'

    @property
    def stops(self) -> bool:
        """True when the plant takes no further step after this fault."""
        return self is CommandFault.DELAY_MISMATCH


@dataclass(frozen=True)
class GateDecision:
    """What the gate made of one command.

    Attributes
    ----------
    value : float or None
        The command to apply [rad/s^2] (the last valid one when the value was refused);
        None when no step may be taken on this message (a stamp fault).
    fault : CommandFault or None
    message : str
        One line naming the value or stamp and the rule; '' when accepted.
    """

    value: Optional[float] = None
    fault: Optional[CommandFault] = None
    message: str = ''


class CommandGate:
    """The rules for commands, shared by the plant node and the batch engine.

    Parameters
    ----------
    max_abs : float
        ``command.max_abs`` [rad/s^2], > 0.
    mode : GateMode or str
        ``lockstep``: a command must carry the stamp of the state the plant waits on, once;
        ``realtime``: a command must be newer than the newest one taken and not newer than
        the plant's current state.
    initial : float
        The command held before any valid one [rad/s^2].
    lead_ns : int
        How far ahead of that stamp (lockstep) or of the plant's time (realtime) a command may
        be stamped [ns]: ``control.delay_steps`` control periods. With a delay the controller
        answers the state of instant k with the command of instant k + 1, which may arrive
        before the plant has published the state of k + 1; the plant keeps it until then.
    period_ns : int, optional
        The control period [ns], to recognise a controller with another delay (see Notes);
        None leaves that check out.

    Notes
    -----
    The plant calls :meth:`open` when it publishes a state that needs a command (lockstep) or
    a new state (realtime), then :meth:`offer` for every command message. Commands are judged
    in the order they arrive, which is the order of their stamps, each once, by the first
    rule it breaks: a second command for a stamp already taken is a duplicate (whatever its
    value), an older one stale, one ahead of the lead a future one.

    A controller with another ``control.delay_steps`` shows in its first answer: with
    ``lead_ns = 0`` it is stamped one period ahead of the state it answers (a delayed
    controller's); with a lead, it carries the stamp of the plant's first state, for which a
    delayed controller never sends a command. Either is :attr:`CommandFault.DELAY_MISMATCH`.
    After :meth:`reset` only the first of the two is looked for (an answer to the state
    before the reset may carry the new first stamp).
    """

    def __init__(self, max_abs: float, mode: GateMode | str = GateMode.LOCKSTEP,
                 initial: float = 0.0, lead_ns: int = 0, period_ns: Optional[int] = None
                 ) -> None:
        self.mode = GateMode(mode)
        self.max_abs = max_abs
        self.held = float(initial)
        if isinstance(lead_ns, bool) or not isinstance(lead_ns, int) or lead_ns < 0:
            raise ValueError(f'lead_ns must be an integer >= 0, found {lead_ns!r}')
        self.lead_ns = lead_ns
        if period_ns is not None and (isinstance(period_ns, bool) or
                                      not isinstance(period_ns, int) or period_ns <= 0):
            raise ValueError(f'period_ns must be an integer > 0 or None, found {period_ns!r}')
        self.period_ns = period_ns
        # lockstep: stamp awaiting a command; realtime: plant time
        self._expected_ns: Optional[int] = None
        self._taken_ns: Optional[int] = None  # stamp of the newest command taken
        self._first_ns: Optional[int] = None  # the first state published since the gate was made
        self._opened = False

    @property
    def max_abs(self) -> float:
        """``command.max_abs`` [rad/s^2]."""
        return self._max_abs

    @max_abs.setter
    def max_abs(self, value: float) -> None:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                not math.isfinite(value) or value <= 0:
            raise ValueError(f'command.max_abs must be a finite float > 0, found {value!r}')
        self._max_abs = float(value)

    @property
    def expected_ns(self) -> Optional[int]:
        """Stamp of the state the gate waits on (lockstep) or the plant's time (realtime)."""
        return self._expected_ns

    def open(self, t_ns: int) -> None:
        """The plant published the state stamped ``t_ns`` [ns] (a new one, not a resend)."""
        if not self._opened:
            self._opened = True
            self._first_ns = t_ns
        self._expected_ns = t_ns

    def reset(self, t_ns: Optional[int] = None) -> None:
        """Forget the stamps taken (plant reset); the next state opens a clean exchange."""
        self._expected_ns = t_ns
        self._taken_ns = None
        self._first_ns = None
        self._opened = True

    def offer(self, t_ns: int, u: float) -> GateDecision:
        """Judge the command ``u`` [rad/s^2] stamped ``t_ns`` [ns].

        Returns
        -------
        GateDecision
        """
        expected = self._expected_ns
        if expected is not None and self._taken_ns is None:
            mismatch = self._mismatch(t_ns, expected)
            if mismatch is not None:
                return mismatch
        if self._taken_ns is not None and t_ns == self._taken_ns:
            return GateDecision(None, CommandFault.DUPLICATE,
                                f'second command for stamp {t_ns} ns refused')
        if self.mode is GateMode.LOCKSTEP:
            if expected is None:
                return GateDecision(None, CommandFault.FUTURE,
                                    f'command stamped {t_ns} ns refused: no state was published')
            if t_ns < expected or (self._taken_ns is not None and t_ns < self._taken_ns):
                return GateDecision(None, CommandFault.STALE,
                                    f'command stamped {t_ns} ns refused: the plant is at '
                                    f'{expected} ns (out of order)')
            if t_ns > expected + self.lead_ns:
                return GateDecision(None, CommandFault.FUTURE,
                                    f'command stamped {t_ns} ns refused: no state with that stamp '
                                    f'was published (plant at {expected} ns)' + self._lead_text())
        else:
            if self._taken_ns is not None and t_ns < self._taken_ns:
                return GateDecision(None, CommandFault.STALE,
                                    f'command stamped {t_ns} ns refused: not newer than '
                                    f'{self._taken_ns} ns')
            if expected is not None and t_ns > expected + self.lead_ns:
                return GateDecision(None, CommandFault.FUTURE,
                                    f"command stamped {t_ns} ns refused: newer than the plant's "
                                    f'state at {expected} ns' + self._lead_text())
        self._taken_ns = t_ns
        return self._judge_value(t_ns, u)

    def _mismatch(self, t_ns: int, expected: int) -> Optional[GateDecision]:
        """The delay-mismatch decision for the first command of a run, else None."""
        if self.lead_ns == 0 and self.period_ns is not None and \
                t_ns == expected + self.period_ns:
            return GateDecision(None, CommandFault.DELAY_MISMATCH,
                                f'command stamped {t_ns} ns refused: one control period ahead of '
                                f'the state at {expected} ns, as a controller with '
                                'control.delay_steps = 1 stamps it, but the plant has '
                                'control.delay_steps = 0: give both nodes the same value; the '
                                'plant stops')
        if self.lead_ns > 0 and self._first_ns is not None and t_ns == self._first_ns:
            return GateDecision(None, CommandFault.DELAY_MISMATCH,
                                f"command stamped {t_ns} ns refused: it answers the plant's first "
                                'state with its own stamp, as a controller with '
                                'control.delay_steps = 0 does, but the plant has '
                                'control.delay_steps = 1: give both nodes the same value; the '
                                'plant stops')
        return None

    def _lead_text(self) -> str:
        if self.lead_ns:
            return f' plus a lead of {self.lead_ns} ns'
        # A controller with control.delay_steps = 1 stamps its answers one period ahead.
        return ('; a command stamped ahead comes from a controller with control.delay_steps = '
                '1: give both nodes the same value')

    def _judge_value(self, t_ns: int, u: float) -> GateDecision:
        if not isinstance(u, float):
            u = float(u)
        if not math.isfinite(u):
            return GateDecision(self.held, CommandFault.NON_FINITE,
                                f'command {u!r} at stamp {t_ns} ns refused: not finite; holding '
                                f'{self.held:g} rad/s^2')
        if abs(u) > self._max_abs:
            return GateDecision(self.held, CommandFault.LIMIT,
                                f'command {u!r} rad/s^2 at stamp {t_ns} ns refused: |u| > '
                                f'command.max_abs = {self._max_abs:g}; holding {self.held:g}')
        self.held = u
        return GateDecision(u)


class StepAssembler:
    """The input messages of one stamp, collected until all are there.

    Parameters
    ----------
    inputs : sequence of str
        The names of the inputs a step needs, each once per stamp.

    Notes
    -----
    :meth:`add` returns the complete inputs of a stamp once its last input arrived and
    forgets that stamp and every older one (an older incomplete stamp can no longer be
    answered: the plant moved on). An input of a stamp at or below :attr:`done_ns` is
    refused (returns None) without being kept.
    """

    def __init__(self, inputs: Iterable[str]) -> None:
        self.inputs = tuple(inputs)
        if not self.inputs or len(set(self.inputs)) != len(self.inputs):
            raise ValueError(f'inputs must be distinct names, at least one; found '
                             f'{self.inputs!r}')
        self._count = len(self.inputs)
        self._pending: dict[int, dict[str, Any]] = {}  # stamp -> {name: value}
        self._first_seen: dict[int, float] = {}  # stamp -> time its first input arrived [s]
        self.done_ns: Optional[int] = None  # newest stamp completed

    def add(self, t_ns: int, name: str, value: Any, now: float = 0.0
            ) -> Optional[dict[str, Any]]:
        """Keep input ``name`` of stamp ``t_ns`` [ns] (arrival time ``now`` [s]).

        Returns
        -------
        dict or None
            Input name -> value when the stamp is complete with this input, else None.

        Raises
        ------
        KeyError
            When ``name`` is not one of :attr:`inputs`.
        """
        if name not in self.inputs:
            raise KeyError(f'input {name!r} refused: not one of {", ".join(self.inputs)}')
        if self.done_ns is not None and t_ns <= self.done_ns:
            return None
        entry = self._pending.get(t_ns)
        if entry is None:
            entry = self._pending[t_ns] = {}
            self._first_seen[t_ns] = now
        entry[name] = value
        if len(entry) < self._count:
            return None
        self.discard_through(t_ns)
        self.done_ns = t_ns
        return entry

    def discard_through(self, t_ns: int) -> None:
        """Forget every stamp at or below ``t_ns`` [ns]."""
        for stamp in [s for s in self._pending if s <= t_ns]:
            del self._pending[stamp]
            del self._first_seen[stamp]

    def reset(self) -> None:
        """Forget everything (the plant was reset: stamps may be taken again)."""
        self._pending.clear()
        self._first_seen.clear()
        self.done_ns = None

    @property
    def waiting(self) -> bool:
        """True when some stamp has inputs but is not complete."""
        return bool(self._pending)

    def oldest(self) -> Optional[tuple[int, float]]:
        """The oldest incomplete stamp [ns] and the time its first input arrived [s].

        Returns
        -------
        (int, float) or None
        """
        if not self._pending:
            return None
        stamp = min(self._pending)
        return stamp, self._first_seen[stamp]

    def missing(self, t_ns: int) -> tuple[str, ...]:
        """Names of the inputs of stamp ``t_ns`` that have not arrived, in input order."""
        entry = self._pending.get(t_ns, {})
        return tuple(name for name in self.inputs if name not in entry)

    def overtaken(self, t_ns: int) -> tuple[str, ...]:
        """The missing inputs of ``t_ns`` of which a newer stamp arrived (they are stale)."""
        return tuple(name for name in self.missing(t_ns)
                     if any(name in entry for stamp, entry in self._pending.items()
                            if stamp > t_ns))


class Reply(str, Enum):
    """What a node does with the state of one stamp (:meth:`Responder.classify`)."""

    NEW = 'new'  # not answered yet: compute the answer
    RESEND = 'resend'  # the newest answered stamp again: send the same answer again
    STALE = 'stale'  # older than the newest answered stamp: ignore


class Responder:
    """Answer the state of a stamp once; resend the same answer when it is sent again.

    A node computes its answer (a command, a desired trajectory) once per stamp, so the
    states of a law or a schedule advance exactly once per step whatever the transport
    repeats. The plant sends a state again when no command came: the answer may have been
    lost, so it is sent again, unchanged.

    Parameters
    ----------
    depth : int
        How many of the newest answers are kept for resending, >= 1. With
        ``control.delay_steps = 1`` the plant waits on the answer to the state before its
        newest one, so the controller keeps two.
    """

    def __init__(self, depth: int = 1) -> None:
        if isinstance(depth, bool) or not isinstance(depth, int) or depth < 1:
            raise ValueError(f'depth must be an integer >= 1, found {depth!r}')
        self.depth = depth
        self._answers: dict[int, Any] = {}  # stamp -> answer, the newest ``depth`` stamps
        self.answered_ns: Optional[int] = None

    @property
    def answer(self) -> Any:
        """The newest answer (None before the first)."""
        # answered_ns is None before the first answer: no key, so None.
        return self._answers.get(self.answered_ns)  # type: ignore[arg-type]

    def classify(self, t_ns: int) -> Reply:
        """:class:`Reply` for the state stamped ``t_ns`` [ns]."""
        if self.answered_ns is None or t_ns > self.answered_ns:
            return Reply.NEW
        return Reply.RESEND if t_ns in self._answers else Reply.STALE

    def record(self, t_ns: int, answer: Any) -> None:
        """The state stamped ``t_ns`` [ns] was answered with ``answer`` (None: no message)."""
        self.answered_ns = t_ns
        self._answers[t_ns] = answer
        while len(self._answers) > self.depth:
            del self._answers[min(self._answers)]

    def resend(self, t_ns: int) -> Any:
        """The answer to send again for a re-sent state stamped ``t_ns``, else None."""
        return self._answers.get(t_ns)

    def reset(self) -> None:
        """Forget the answers (the plant was reset)."""
        self.answered_ns = None
        self._answers.clear()


class FlowWindow:
    """The plant's flow control against the bag recorder (``sync.recorder_window``).

    Parameters
    ----------
    window_steps : int
        At most this many plant steps published ahead of the newest step the recorder
        reported on disk; 0 disables flow control.
    step_ns : int
        Plant step [ns], > 0.

    Notes
    -----
    The recorder reports the newest stamp on disk (``recorder_progress``); before its first
    report it is not known to be ready.
    """

    def __init__(self, window_steps: int, step_ns: int) -> None:
        if isinstance(window_steps, bool) or not isinstance(window_steps, int) or \
                window_steps < 0:
            raise ValueError(f'sync.recorder_window = {window_steps!r} refused: must be an '
                             'integer >= 0')
        if isinstance(step_ns, bool) or not isinstance(step_ns, int) or step_ns <= 0:
            raise ValueError(f'step_ns = {step_ns!r} refused: must be an integer > 0')
        self.window_steps = window_steps
        self.step_ns = step_ns
        # newest stamp on disk; None before the recorder spoke
        self.recorded_ns: Optional[int] = None

    @property
    def enabled(self) -> bool:
        """True when the plant waits for the recorder."""
        return self.window_steps > 0

    @property
    def ready(self) -> bool:
        """True when stepping may start: flow control off, or the recorder reported."""
        return not self.enabled or self.recorded_ns is not None

    def progress(self, t_ns: int) -> None:
        """The recorder reported stamp ``t_ns`` [ns] on disk (reports may come out of order)."""
        if self.recorded_ns is None or t_ns > self.recorded_ns:
            self.recorded_ns = t_ns

    def allows(self, next_ns: int) -> bool:
        """True when the state stamped ``next_ns`` [ns] may be published now."""
        if not self.enabled:
            return True
        if self.recorded_ns is None:
            return False
        return next_ns - self.recorded_ns <= self.window_steps * self.step_ns

    def recorded(self, t_ns: int) -> bool:
        """True when the recorder has the state stamped ``t_ns`` (or flow control is off)."""
        return not self.enabled or (self.recorded_ns is not None and self.recorded_ns >= t_ns)


#: A realtime timer holds ``plant.step`` when its median period is within this fraction of it,
TIMER_MEDIAN_TOLERANCE = 0.02
#: its 99th percentile under this many periods,
TIMER_TAIL_PERIODS = 2.0
#: and the simulated time of its ticks at least this fraction of their wall time (below, the
#: run goes in slow motion: the timer lost ticks; one stall of a few periods in a window is no
#: slow motion, and shows in the 99th percentile).
TIMER_MIN_FACTOR = 0.95


@dataclass(frozen=True)
class TimerVerdict:
    """What :func:`judge_timer` found.

    Attributes
    ----------
    p50_s, p99_s : float
        Median and 99th percentile of the intervals between ticks [s].
    factor : float
        Real-time factor of the ticks: one step each, over the wall time they took.
    slow : bool
        The run goes in slow motion: the median is off by more than
        :data:`TIMER_MEDIAN_TOLERANCE`, or the factor under :data:`TIMER_MIN_FACTOR`.
    holds : bool
        Not slow, and the 99th percentile under :data:`TIMER_TAIL_PERIODS` periods.
    """

    p50_s: float
    p99_s: float
    factor: float
    slow: bool
    holds: bool


def judge_timer(tick_times: ArrayLike, step_s: float) -> TimerVerdict:
    """Judge a realtime plant's timer from the wall times of its ticks.

    Parameters
    ----------
    tick_times : sequence of float
        Wall time of each tick [s], increasing, at least two.
    step_s : float
        ``plant.step`` [s], > 0.

    Returns
    -------
    TimerVerdict
    """
    ticks = np.asarray(tick_times, dtype=float)
    if ticks.ndim != 1 or ticks.size < 2:
        raise ValueError(f'tick_times must hold at least two times, found {ticks.size}')
    if not step_s > 0:
        raise ValueError(f'step_s must be > 0, found {step_s!r}')
    periods = np.diff(ticks)
    p50, p99 = (float(v) for v in np.percentile(periods, [50, 99]))
    wall = float(ticks[-1] - ticks[0])
    factor = periods.size * step_s / wall if wall > 0 else math.inf
    slow = abs(p50 - step_s) > TIMER_MEDIAN_TOLERANCE * step_s or factor < TIMER_MIN_FACTOR
    return TimerVerdict(p50, p99, factor, slow, not slow and p99 < TIMER_TAIL_PERIODS * step_s)
