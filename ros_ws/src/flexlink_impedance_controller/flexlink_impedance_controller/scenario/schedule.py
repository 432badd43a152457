"""The free/contact schedule of a scenario on the plant step grid (no rclpy).

The ROS scenario node and the ROS-free engines both drive a run through
:class:`ScenarioSchedule`, so both switch at the identical plant step. Pipelined: what the
schedule decides from the state of step k (:meth:`ScenarioSchedule.update`) applies from
step k + 1 in every engine; the controller's step k uses the x_d of the phase decided from
the states up to k - 1.
"""

from dataclasses import dataclass, field
from enum import Enum
from typing import Any

from flexlink_msgs_py.contract import ScenarioEvent

from flexlink_impedance_controller.scenario.schema import Scenario

__all__ = ['SwitchAction', 'ScenarioSchedule', 'Phase']


class Phase(str, Enum):
    """The phase of a scenario (:attr:`ScenarioSchedule.phase`)."""

    #: Before the switch: the free gains and the free desired trajectory.
    FREE = 'free'
    #: From the switch on: the contact gains and the constant contact x_d.
    CONTACT = 'contact'


@dataclass(frozen=True)
class SwitchAction:
    """One action the schedule asks for at a step.

    Attributes
    ----------
    what : str
        The text of a :class:`~flexlink_msgs_py.contract.ScenarioEvent`, the ``what`` of the
        action's event: ``CONTACT_GAINS`` (set ``parameters`` on the controller) or
        ``CONTACT_DESIRED`` (switch the desired trajectory to the constant
        ``desired_position_m``). The text, not the member: the engines and the scenario node
        write it into events and messages as it is.
    step_index : int
        Plant step at which the debounce completed.
    time_ns : int
        Simulated time of that step [ns].
    parameters : dict
        Controller parameters to set (``contact_gains`` only; empty otherwise).
    desired_position_m : float or None
        New constant x_d [m] (``contact_desired`` only).
    reason : str
        Human-readable cause, for ``scenario_events``.
    """

    what: str
    step_index: int
    time_ns: int
    parameters: dict = field(default_factory=dict)
    desired_position_m: float | None = None
    reason: str = ''

    @property
    def time_s(self) -> float:
        """Simulated time of the step [s] (correctly rounded, as parsed from an event)."""
        return self.time_ns / 1e9

    def describe(self) -> str:
        """The reason an accepted action reports on ``scenario_events`` (both engines)."""
        if self.what == ScenarioEvent.CONTACT_DESIRED:
            return f'x_d = {self.desired_position_m:g} m; {self.reason}'
        summary = ', '.join(f'{k} = {v!r}' for k, v in self.parameters.items())
        return f'{summary}; {self.reason}' if summary else self.reason


class ScenarioSchedule:
    """Phase logic of a scenario on the plant step grid.

    Parameters
    ----------
    scenario : Scenario
    step_ns : int
        Plant step [ns], > 0.

    Notes
    -----
    Feed every plant step in order to :meth:`update` with the measured contact force of that
    step. A step counts when ``force > force_threshold``; the switch happens once, at the
    step where ``debounce_steps`` consecutive counting steps are complete. A repeated step
    index (a state sent again) is ignored; a skipped index breaks the consecutive run.
    """

    def __init__(self, scenario: Scenario, step_ns: int) -> None:
        if not isinstance(scenario, Scenario):
            raise TypeError(f'scenario must be a Scenario, found {type(scenario).__name__}')
        if isinstance(step_ns, bool) or not isinstance(step_ns, int):
            raise TypeError(f'step_ns must be an integer number of nanoseconds, found '
                            f'{type(step_ns).__name__}')
        if step_ns <= 0:
            raise ValueError(f'step_ns must be > 0, found {step_ns}')
        self.scenario = scenario
        self.step_ns = step_ns
        self.duration_ns = int(round(scenario.duration_s * 1e9))
        self._phase = Phase.FREE
        self._consecutive = 0
        self._last_index: int | None = None
        self.switch_step_index: int | None = None

    @property
    def phase(self) -> 'Phase':
        """:attr:`Phase.FREE` before the switch, :attr:`Phase.CONTACT` after."""
        return self._phase

    @property
    def switch_time_s(self) -> float | None:
        """Simulated time of the switch [s], None before it."""
        if self.switch_step_index is None:
            return None
        return self.switch_step_index * self.step_ns * 1e-9

    def initial_parameters(self) -> tuple[dict[str, Any], dict[str, Any]]:
        """Parameters to apply before the first step.

        Returns
        -------
        (dict, dict)
            Plant parameter overrides (with ``simulated_plant``) and controller parameters
            of the free phase.
        """
        return (dict(self.scenario.plant_params, **self.scenario.simulated_plant),
                dict(self.scenario.free_gains))

    def update(self, step_index: int, force: float) -> list[SwitchAction]:
        """Account for one plant step and return the switch actions due at it.

        Parameters
        ----------
        step_index : int
            Plant step index k (time k * step_ns), non-decreasing between calls.
        force : float
            Measured contact force at that step [N].

        Returns
        -------
        list of SwitchAction
            Empty except at the one step where contact detection completes.
        """
        if isinstance(step_index, bool) or not isinstance(step_index, int):
            raise TypeError(f'step_index must be an integer, found {type(step_index).__name__}')
        if self._last_index is not None and step_index < self._last_index:
            raise ValueError(f'step_index went back from {self._last_index} to {step_index}')
        if step_index == self._last_index:
            return []
        consecutive = self._last_index is not None and step_index == self._last_index + 1
        self._last_index = step_index
        detection = self.scenario.contact_detection
        if self._phase != Phase.FREE or detection is None:
            return []
        force = float(force)
        if force > detection.force_threshold_n:  # NaN never counts
            self._consecutive = self._consecutive + 1 if consecutive else 1
        else:
            self._consecutive = 0
        if self._consecutive < detection.debounce_steps:
            return []
        self._phase = Phase.CONTACT
        self.switch_step_index = step_index
        time_ns = step_index * self.step_ns
        reason = (f'contact force above {detection.force_threshold_n:g} N for '
                  f'{detection.debounce_steps} consecutive steps (f = {force:.6g} N)')
        actions = []
        pinned = self.scenario.contact_pinned
        if pinned:
            reason += '; pinned by --set, left as set: ' + ', '.join(
                f'{name} = {self.scenario.pinned[name]!r} (scenario: {value!r})'
                for name, value in pinned.items())
        if self.scenario.contact_gains or pinned:
            actions.append(SwitchAction(ScenarioEvent.CONTACT_GAINS.value, step_index, time_ns,
                                        parameters=dict(self.scenario.contact_gains),
                                        reason=reason))
        # a scenario with a contact phase has its contact trajectory
        actions.append(SwitchAction(ScenarioEvent.CONTACT_DESIRED.value, step_index, time_ns,
                                    desired_position_m=(
                                        self.scenario.contact_desired  # type: ignore[union-attr]
                                        .position_m),
                                    reason=reason))
        return actions

    def desired(self, t_s: float) -> tuple[float, float, float]:
        """Desired tip trajectory of the current phase.

        Parameters
        ----------
        t_s : float
            Simulated time [s].

        Returns
        -------
        (float, float, float)
            x_d [m], x_d' [m/s], x_d'' [m/s^2]; constant with zero derivatives after the
            switch.
        """
        if self._phase == Phase.CONTACT:
            return self.scenario.contact_desired.evaluate(t_s)  # type: ignore[union-attr]
        return self.scenario.free_desired.evaluate(t_s)

    def finished(self, step_index: int) -> bool:
        """True when step ``step_index`` is at or past the scenario duration.

        The state of that step is the last one of the run; no command is needed for it.
        """
        return step_index * self.step_ns >= self.duration_ns
