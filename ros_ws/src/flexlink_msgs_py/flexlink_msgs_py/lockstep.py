"""The lockstep protocol's ROS-free rules: sampling grid and command gate (no rclpy).

The plant node and the batch engine both run these classes, so a command is judged by one
rule whichever engine runs it:

* :class:`SamplingGrid` says which plant steps are control instants: the controller
  computes at every whole multiple of ``control.period`` and the plant holds the command in
  between (``control.period`` must be a whole multiple of ``plant.step``).
* :class:`CommandGate` decides what the plant does with a command: apply it, hold the last
  valid one (non-finite or ``|u| > command.max_abs``), or take no step on it (stale,
  duplicate or future stamp).
"""

from dataclasses import dataclass
from enum import Enum
import math

from .params import ParameterError

__all__ = ['SamplingGrid', 'CommandGate', 'CommandFault', 'GateMode', 'Verdict']


def _to_ns(seconds, name):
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

    def __post_init__(self):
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
    def from_seconds(cls, step_s, period_s):
        """Grid of ``plant.step`` and ``control.period`` given in seconds."""
        return cls(_to_ns(step_s, 'plant.step'), _to_ns(period_s, 'control.period'))

    @property
    def ratio(self):
        """Plant steps per control period."""
        return self.period_ns // self.step_ns

    def is_control_instant(self, t_ns):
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


@dataclass(frozen=True)
class Verdict:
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

    value: float = None
    fault: CommandFault = None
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

    Notes
    -----
    The plant calls :meth:`open` when it publishes a state that needs a command (lockstep) or
    a new state (realtime), then :meth:`offer` for every command message.
    """

    def __init__(self, max_abs, mode=GateMode.LOCKSTEP, initial=0.0):
        self.mode = GateMode(mode)
        self.max_abs = max_abs
        self.held = float(initial)
        self._expected_ns = None  # lockstep: stamp awaiting a command; realtime: plant time
        self._taken_ns = None  # stamp of the newest command taken

    @property
    def max_abs(self):
        """``command.max_abs`` [rad/s^2]."""
        return self._max_abs

    @max_abs.setter
    def max_abs(self, value):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                not math.isfinite(value) or value <= 0:
            raise ValueError(f'command.max_abs must be a finite float > 0, found {value!r}')
        self._max_abs = float(value)

    @property
    def expected_ns(self):
        """Stamp of the state the gate waits on (lockstep) or the plant's time (realtime)."""
        return self._expected_ns

    def open(self, t_ns):
        """The plant published the state stamped ``t_ns`` [ns] (a new one, not a resend)."""
        self._expected_ns = t_ns

    def reset(self, t_ns=None):
        """Forget the stamps taken (plant reset); the next state opens a clean exchange."""
        self._expected_ns = t_ns
        self._taken_ns = None

    def offer(self, t_ns, u):
        """Judge the command ``u`` [rad/s^2] stamped ``t_ns`` [ns].

        Returns
        -------
        Verdict
        """
        expected = self._expected_ns
        if self.mode is GateMode.LOCKSTEP:
            if expected is None:
                return Verdict(None, CommandFault.FUTURE,
                               f'command stamped {t_ns} ns refused: no state was published')
            if t_ns < expected:
                return Verdict(None, CommandFault.STALE,
                               f'command stamped {t_ns} ns refused: the plant is at '
                               f'{expected} ns (duplicate or out of order)')
            if t_ns > expected:
                return Verdict(None, CommandFault.FUTURE,
                               f'command stamped {t_ns} ns refused: no state with that stamp '
                               f'was published (plant at {expected} ns)')
            if self._taken_ns == t_ns:
                return Verdict(None, CommandFault.DUPLICATE,
                               f'second command for stamp {t_ns} ns refused')
        else:
            if self._taken_ns is not None and t_ns <= self._taken_ns:
                return Verdict(None, CommandFault.STALE,
                               f'command stamped {t_ns} ns refused: not newer than '
                               f'{self._taken_ns} ns')
            if expected is not None and t_ns > expected:
                return Verdict(None, CommandFault.FUTURE,
                               f"command stamped {t_ns} ns refused: newer than the plant's "
                               f'state at {expected} ns')
        self._taken_ns = t_ns
        return self._judge_value(t_ns, u)

    def _judge_value(self, t_ns, u):
        if not isinstance(u, float):
            u = float(u)
        if not math.isfinite(u):
            return Verdict(self.held, CommandFault.NON_FINITE,
                           f'command {u!r} at stamp {t_ns} ns refused: not finite; holding '
                           f'{self.held:g} rad/s^2')
        if abs(u) > self._max_abs:
            return Verdict(self.held, CommandFault.LIMIT,
                           f'command {u!r} rad/s^2 at stamp {t_ns} ns refused: |u| > '
                           f'command.max_abs = {self._max_abs:g}; holding {self.held:g}')
        self.held = u
        return Verdict(u)
