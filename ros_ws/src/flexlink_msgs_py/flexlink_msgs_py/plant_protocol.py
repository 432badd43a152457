"""The plant's side of the lockstep and realtime protocol, without ROS (no rclpy).

The plant node calls these objects with plain values (times in ns of simulated time or in s of
wall time, commands as floats) and turns their answers into messages and log lines; the
reference engine runs the same :class:`DelayQueue`. Each is tested without a graph
(``tests/unit/flexlink_msgs_py/test_plant_protocol.py``):

* :class:`DelayQueue`: the commands that came before their control instant (with
  ``control.delay_steps = 1`` the controller answers the state of instant k with the command of
  instant k + 1), what applies at each control instant (:class:`Taken`: the command stamped for
  it, the held command at the first instant of a delayed run, or none yet) and the state of the
  previous control instant, which the plant sends again before the current one while it waits.
* :class:`RealtimeSteps`: the realtime clock's command of each step (held between control
  instants; a control instant without its command is late, counted, and ``realtime.fallback``
  applies), the wall times of its ticks, and the judgement of the timer over its first
  :data:`REALTIME_CHECK_TICKS` ticks (:class:`BudgetJudgement`, from
  :func:`~flexlink_msgs_py.lockstep.judge_timer`).
* :class:`StartGate`: when the plant may publish its first state (a command publisher
  discovered ``lockstep.start_delay`` ago, and the bag recorder ready when flow control is on).
* :class:`ResendWatchdog`: when the plant, waiting on a command, sends its state again
  (``lockstep.resend_period``) and when it warns that it is waiting (``lockstep.warn_timeout``).
"""

from dataclasses import dataclass
from enum import Enum
from typing import Any, Dict, Generic, List, Optional, TypeVar

import numpy as np

from flexlink_msgs_py.lockstep import judge_timer, SamplingGrid, TimerVerdict

__all__ = ['DelayQueue', 'Taken', 'TakenSource', 'RealtimeSteps', 'RealtimeCommand',
           'BudgetJudgement', 'BudgetOutcome', 'StartGate', 'StartState', 'ResendWatchdog',
           'WatchDecision', 'REALTIME_CHECK_TICKS', 'LATE_REPORT_EVERY']

#: Realtime: the timer ticks over which the plant judges its timer (the first ones: at start;
#: then every window of as many ticks).
REALTIME_CHECK_TICKS = 500

#: Realtime: a ``late_command`` event is published on the first late step and every this many.
LATE_REPORT_EVERY = 100

#: The type of a published state the queue keeps for resending (the plant's sample).
SampleT = TypeVar('SampleT')


class TakenSource(str, Enum):
    """Where the command of a control instant comes from (:meth:`DelayQueue.take`)."""

    #: The command stamped for this instant came.
    QUEUED = 'queued'
    #: The first control instant of a delayed run (or after a reset): no command can exist for
    #: it, the held command applies.
    FIRST = 'first'
    #: No command for this instant has come (yet).
    MISSING = 'missing'


@dataclass(frozen=True)
class Taken:
    """What applies at one control instant.

    Attributes
    ----------
    source : TakenSource
    value : float or None
        The queued command [rad/s^2] when ``source`` is :attr:`TakenSource.QUEUED`, else None.
    """

    source: TakenSource
    value: Optional[float] = None

    def command(self, held: float) -> Optional[float]:
        """The command to apply [rad/s^2]: the queued one, ``held`` at the first instant of a
        delayed run, None when it is missing."""
        if self.source is TakenSource.QUEUED:
            return self.value
        if self.source is TakenSource.FIRST:
            return held
        return None


class DelayQueue(Generic[SampleT]):
    """The delay-1 command queue: commands kept until their control instant.

    Parameters
    ----------
    grid : SamplingGrid
        Plant steps and control instants.
    delay_steps : int
        ``control.delay_steps``, 0 or 1.
    first_ns : int
        The first control instant of the run [ns] (the plant's initial time).

    Notes
    -----
    A command is stamped with the control instant at which it applies. With
    ``delay_steps = 1`` the controller computes it from the state of the instant before, so it
    may come before the plant has published the state of its own instant: :meth:`push` keeps
    it, and :meth:`take` gives it at that instant. At the first instant of a delayed run no
    command can exist (none was computed before it): :meth:`take` says
    :attr:`TakenSource.FIRST` and the plant applies its held command (0 at the start). With
    ``delay_steps = 0`` a command is taken at the instant it is stamped with and there is no
    such first instant.

    The queue also keeps the states of the two newest control instants (:meth:`published`):
    with a delay, the command awaited at instant k answers the state of instant k - 1, so a
    plant that waits sends :attr:`resend_first` again before its current state.
    """

    def __init__(self, grid: SamplingGrid, delay_steps: int, first_ns: int) -> None:
        if isinstance(delay_steps, bool) or delay_steps not in (0, 1):
            raise ValueError(f'control.delay_steps = {delay_steps!r} refused: must be 0 or 1')
        self.grid = grid
        self.delay_steps = delay_steps
        self.first_ns = first_ns
        self._commands: Dict[int, float] = {}  # stamp -> command not applied yet
        self._previous: Optional[SampleT] = None  # the state of the previous control instant
        self._instant: Optional[SampleT] = None  # the state of the newest control instant

    @property
    def lead_ns(self) -> int:
        """How far ahead of the state it answers a command is stamped [ns]."""
        return self.delay_steps * self.grid.period_ns

    def __len__(self) -> int:
        """The number of commands kept."""
        return len(self._commands)

    def push(self, t_ns: int, u: float) -> None:
        """Keep the command ``u`` [rad/s^2] stamped ``t_ns`` [ns] until its instant."""
        self._commands[t_ns] = u

    def discard_before(self, t_ns: int) -> None:
        """Forget every command stamped before ``t_ns`` [ns]: it came after its instant."""
        for stamp in [s for s in self._commands if s < t_ns]:
            del self._commands[stamp]

    def take(self, t_ns: int) -> Taken:
        """What applies at the control instant ``t_ns`` [ns].

        A queued command is taken once; commands stamped before ``t_ns`` are forgotten (they
        can no longer apply).
        """
        self.discard_before(t_ns)
        if t_ns in self._commands:
            return Taken(TakenSource.QUEUED, self._commands.pop(t_ns))
        if self.delay_steps and t_ns == self.first_ns:
            return Taken(TakenSource.FIRST)
        return Taken(TakenSource.MISSING)

    def published(self, t_ns: int, sample: SampleT) -> None:
        """The plant published a new state ``sample`` stamped ``t_ns`` [ns] (not a resend)."""
        if self.grid.is_control_instant(t_ns):
            self._previous, self._instant = self._instant, sample

    @property
    def resend_first(self) -> Optional[SampleT]:
        """The state to send again before the current one while waiting: with a delay the
        awaited command answers the previous control instant's state; None without one."""
        return self._previous if self.delay_steps else None

    def reset(self, first_ns: int) -> None:
        """Forget commands and states (plant reset); ``first_ns`` is the new first instant."""
        self._commands.clear()
        self.first_ns = first_ns
        self._previous = self._instant = None


@dataclass(frozen=True)
class RealtimeCommand:
    """The command of one realtime step (:meth:`RealtimeSteps.command`).

    Attributes
    ----------
    value : float
        The command applied over the step [rad/s^2].
    late : bool
        The step is a control instant whose command had not come: ``value`` is the fallback.
    report : bool
        A late step on which a ``late_command`` event is due (the first, then every
        :data:`LATE_REPORT_EVERY`).
    """

    value: float
    late: bool = False
    report: bool = False


class BudgetOutcome(str, Enum):
    """What the plant does with one judgement of its realtime timer."""

    #: At start: the timer holds ``plant.step`` (logged).
    HOLDS = 'holds'
    #: At start: the median holds, the tail does not (a warning, level 1; the run goes on).
    TAIL = 'tail'
    #: At start: slow motion (the median is off, or the real-time factor too low): the plant
    #: stops (an error, level 2).
    SLOW = 'slow'
    #: Later: the timer no longer holds (a warning, said once).
    NO_LONGER_HOLDS = 'no_longer_holds'
    #: Later: nothing to say.
    QUIET = 'quiet'


@dataclass(frozen=True)
class BudgetJudgement:
    """One judgement of the realtime timer (:meth:`RealtimeSteps.judge_budget`).

    Attributes
    ----------
    outcome : BudgetOutcome
    verdict : TimerVerdict
        The figures.
    intervals : int
        The number of tick intervals judged.
    """

    outcome: BudgetOutcome
    verdict: TimerVerdict
    intervals: int


class RealtimeSteps:
    """The realtime clock's policy: each step's command, late steps, the timer's ticks.

    Parameters
    ----------
    queue : DelayQueue
        The commands that came, stamped with their instants.
    hold_on_late : bool
        ``realtime.fallback``: True holds the last valid command at a late step (``hold``),
        False applies zero (``zero``). May be changed between steps.
    check_ticks : int
        The ticks of one judgement of the timer (:data:`REALTIME_CHECK_TICKS`).

    Notes
    -----
    The plant calls :meth:`tick` at every timer callback once its clock runs, then
    :meth:`command` for the step; a command stamped before the plant's time came after its
    tick and is never applied. :meth:`budget_due` says when the ticks make a window to judge.
    """

    def __init__(self, queue: DelayQueue[Any], hold_on_late: bool,
                 check_ticks: int = REALTIME_CHECK_TICKS) -> None:
        if isinstance(check_ticks, bool) or not isinstance(check_ticks, int) or check_ticks < 1:
            raise ValueError(f'check_ticks must be an integer >= 1, found {check_ticks!r}')
        self.queue = queue
        self.hold_on_late = hold_on_late
        self.check_ticks = check_ticks
        self.late_steps = 0
        self.tick_times: List[float] = []  # wall time of every timer callback [s]
        self._judged = False
        self._warned = False

    def tick(self, wall_s: float) -> None:
        """The timer called back at wall time ``wall_s`` [s]."""
        self.tick_times.append(wall_s)

    def command(self, now_ns: int, applied: float, held: float) -> RealtimeCommand:
        """The command of the step from ``now_ns`` [ns].

        Parameters
        ----------
        now_ns : int
            The plant's time [ns].
        applied : float
            The command applied over the previous step [rad/s^2] (held between instants).
        held : float
            The last valid command [rad/s^2] (the gate's).

        Returns
        -------
        RealtimeCommand
        """
        queue = self.queue
        queue.discard_before(now_ns)
        if not queue.grid.is_control_instant(now_ns):
            return RealtimeCommand(applied)
        value = queue.take(now_ns).command(held)
        if value is not None:
            return RealtimeCommand(value)
        self.late_steps += 1
        return RealtimeCommand(held if self.hold_on_late else 0.0, True,
                               self.late_steps % LATE_REPORT_EVERY == 1)

    def budget_due(self) -> bool:
        """True when the ticks since the last judgement make a window to judge."""
        count = len(self.tick_times)
        return count % self.check_ticks == 1 and count > 1

    def judge_budget(self, step_s: float) -> BudgetJudgement:
        """Judge the timer over its last ``check_ticks`` ticks against ``plant.step`` [s].

        The first judgement (at start) is :attr:`~BudgetOutcome.HOLDS`,
        :attr:`~BudgetOutcome.TAIL` or :attr:`~BudgetOutcome.SLOW`; later ones are
        :attr:`~BudgetOutcome.NO_LONGER_HOLDS` the first time the timer does not hold, else
        :attr:`~BudgetOutcome.QUIET`.
        """
        ticks = self.tick_times[-self.check_ticks - 1:]
        verdict = judge_timer(ticks, step_s)
        at_start = not self._judged
        self._judged = True
        if not at_start:
            outcome = BudgetOutcome.QUIET
            if not verdict.holds and not self._warned:
                self._warned = True
                outcome = BudgetOutcome.NO_LONGER_HOLDS
        elif verdict.holds:
            outcome = BudgetOutcome.HOLDS
        else:
            outcome = BudgetOutcome.SLOW if verdict.slow else BudgetOutcome.TAIL
        return BudgetJudgement(outcome, verdict, len(ticks) - 1)

    def stats(self, step_s: float) -> Dict[str, Any]:
        """Step-period statistics of the timer and the late-command count.

        Parameters
        ----------
        step_s : float
            ``plant.step`` [s].

        Returns
        -------
        dict
            ``steps``, ``late_steps``, ``period_p50_s``, ``period_p99_s``, ``period_max_s``
            (wall-clock intervals between timer callbacks [s]) and ``realtime_factor``
            (simulated time of the steps over the wall time of their ticks; below 1, the run
            went slower than the wall clock; 0 before two ticks).
        """
        ticks = np.array(self.tick_times)
        periods = np.diff(ticks) if len(ticks) > 1 else np.zeros(1)
        wall = ticks[-1] - ticks[0] if len(ticks) > 1 else 0.0
        return {'steps': len(ticks), 'late_steps': self.late_steps,
                'realtime_factor': float((len(ticks) - 1) * step_s / wall)
                if wall > 0 else 0.0,
                'period_p50_s': float(np.percentile(periods, 50)),
                'period_p99_s': float(np.percentile(periods, 99)),
                'period_max_s': float(np.max(periods))}


class StartState(str, Enum):
    """Where the plant is on its way to the first state (:meth:`StartGate.check`)."""

    #: No command publisher is known.
    NO_PUBLISHER = 'no_publisher'
    #: A publisher was discovered less than ``lockstep.start_delay`` ago.
    MATCHING = 'matching'
    #: Flow control is on and the recorder has not reported yet.
    RECORDER = 'recorder'
    #: As :attr:`RECORDER`, for longer than ``lockstep.warn_timeout`` since the discovery:
    #: said once, the plant warns.
    RECORDER_OVERDUE = 'recorder_overdue'
    #: The plant may publish its first state.
    READY = 'ready'


class StartGate:
    """When the plant may start: a command publisher discovered long enough ago.

    Parameters
    ----------
    start_delay_s : float
        ``lockstep.start_delay`` [s of wall time]: between the discovery of a command
        publisher and the first state, so that every subscriber is matched.
    warn_timeout_s : float
        ``lockstep.warn_timeout`` [s]: after this long since the discovery without the
        recorder's report, :attr:`StartState.RECORDER_OVERDUE` is said once; a realtime plant
        this long after its creation does not wait for a command publisher (:meth:`alone`).
    created_s : float
        Wall time the plant was created at [s] (monotonic).

    Notes
    -----
    The discovery time is forgotten whenever no publisher is seen (a controller that went
    away starts the wait again). Both durations may be changed between checks.
    """

    def __init__(self, start_delay_s: float, warn_timeout_s: float,
                 created_s: float = 0.0) -> None:
        self.start_delay_s = start_delay_s
        self.warn_timeout_s = warn_timeout_s
        self.created_s = created_s
        self.discovered_at: Optional[float] = None  # wall time of the discovery [s]
        self._warned_recorder = False

    def check(self, now_s: float, publishers: int, recorder_ready: bool) -> StartState:
        """Where the start stands at wall time ``now_s`` [s].

        Parameters
        ----------
        now_s : float
            Wall time [s] (monotonic).
        publishers : int
            Command publishers matched.
        recorder_ready : bool
            :attr:`FlowWindow.ready <flexlink_msgs_py.lockstep.FlowWindow.ready>`.

        Returns
        -------
        StartState
        """
        if publishers == 0:
            self.discovered_at = None
            return StartState.NO_PUBLISHER
        if self.discovered_at is None:
            self.discovered_at = now_s
        if now_s - self.discovered_at < self.start_delay_s:
            return StartState.MATCHING
        if not recorder_ready:
            if now_s - self.discovered_at > self.warn_timeout_s and not self._warned_recorder:
                self._warned_recorder = True
                return StartState.RECORDER_OVERDUE
            return StartState.RECORDER
        return StartState.READY

    def alone(self, now_s: float) -> bool:
        """Realtime: True at wall time ``now_s`` [s] when ``warn_timeout_s`` has passed since the
        plant's creation: it publishes its first state without waiting for the start (and
        without a command publisher its clock starts on ``realtime.fallback``)."""
        return now_s - self.created_s > self.warn_timeout_s


@dataclass(frozen=True)
class WatchDecision:
    """What the plant does while it waits on a command (:meth:`ResendWatchdog.check`).

    Attributes
    ----------
    waited_s : float
        Wall time since the newest command or newly published state [s].
    warn : bool
        ``waited_s`` is over ``lockstep.warn_timeout`` and no warning was given since the
        newest command (:meth:`ResendWatchdog.warned`).
    idle_s : float
        Wall time since the newest command or (re)sent state [s].
    resend : bool
        ``idle_s`` is over ``lockstep.resend_period``: send the state again.
    """

    waited_s: float
    warn: bool
    idle_s: float
    resend: bool


class ResendWatchdog:
    """When a waiting plant sends its state again, and when it says it is waiting.

    Parameters
    ----------
    resend_period_s : float
        ``lockstep.resend_period`` [s of wall time].
    warn_timeout_s : float
        ``lockstep.warn_timeout`` [s].
    now_s : float
        Wall time the watch starts at [s] (monotonic).

    Notes
    -----
    Two clocks: the activity (the newest command, or state sent or sent again) decides a
    resend; the wait (the newest command, or newly published state: resends do not count)
    decides the warning, given once per wait. Both durations may be changed between checks.
    """

    def __init__(self, resend_period_s: float, warn_timeout_s: float, now_s: float) -> None:
        self.resend_period_s = resend_period_s
        self.warn_timeout_s = warn_timeout_s
        self.last_activity = now_s  # newest command or (re)sent state [s]
        self.waiting_since = now_s  # newest command or newly published state [s]
        self._warned = False

    def command(self, now_s: float) -> None:
        """A command message came at ``now_s`` [s]: a new wait, a new warning may come."""
        self.last_activity = self.waiting_since = now_s
        self._warned = False

    def published(self, now_s: float, resend: bool = False) -> None:
        """A state was published at ``now_s`` [s]; a resend does not start a new wait."""
        self.last_activity = now_s
        if not resend:
            self.waiting_since = now_s

    def busy(self, now_s: float) -> None:
        """The plant is not waiting on a command at ``now_s`` [s] (paused, or stepping)."""
        self.last_activity = self.waiting_since = now_s

    def check(self, now_s: float) -> WatchDecision:
        """The decision at wall time ``now_s`` [s] (changes nothing)."""
        waited = now_s - self.waiting_since
        idle = now_s - self.last_activity
        return WatchDecision(waited, waited > self.warn_timeout_s and not self._warned, idle,
                             idle > self.resend_period_s)

    def warned(self) -> None:
        """The plant gave the waiting warning (no other until the next command)."""
        self._warned = True

    def resent(self, now_s: float, decision: WatchDecision) -> None:
        """The lockstep plant sent its state again on ``decision`` (taken at ``now_s`` [s]):
        the next resend is due one period after this one was, not after the resend itself,
        so that late timer callbacks do not stretch the resend period."""
        self.last_activity = now_s - (decision.idle_s - self.resend_period_s)
