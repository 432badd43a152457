"""The live view of ``flexlink watch``: tip, force and command of a running graph (no rclpy).

:class:`LiveView` takes the graph's messages as the serialized CDR bytes they came in (a
node's raw subscriptions put them into a bounded
:class:`~flexlink_msgs_py.foxglove.stream.FrameQueue`), decodes them only when it redraws (a
few times a second, away from the subscriptions) and draws three panels over the last
``window_s`` of simulated time: the tip position with x_d and the wall, the contact force, the
hub command u. Messages are decoded with the bags' decoder and read with the contract's
readers, as the analysis reads a bag, so the view shows the numbers the bag holds.
"""

from collections import deque
import os
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from flexlink_msgs_py import contract
from flexlink_msgs_py.bag.io import deserialize
from flexlink_msgs_py.bag.metadata import contract_topic
from flexlink_msgs_py.foxglove.stream import wall_position

from flexlink_impedance_controller.analysis.views import WINDOW_S

__all__ = ['LiveView', 'WATCHED_TOPICS', 'MAX_POINTS', 'layout_path',
           'LAYOUT_FILE']

#: The topics the view reads.
WATCHED_TOPICS = (contract.TIP_STATE, contract.DESIRED_TIP, contract.CONTACT_WRENCH,
                  contract.COMMAND, contract.BEAM_MARKER, contract.SCENARIO_EVENTS)
#: Samples kept per series (a 1 kHz graph: 20 s).
MAX_POINTS = 20_000
#: The Foxglove layout shipped in the package's share/ (``foxglove/flexlink.json``).
LAYOUT_FILE = Path('foxglove') / 'flexlink.json'


def layout_path() -> Path:
    """Where the Foxglove layout is: the installed share/ folder, else the source tree's."""
    try:
        from ament_index_python.packages import get_package_share_directory
        installed = Path(get_package_share_directory('flexlink_impedance_controller'))
    except (ImportError, LookupError, OSError, ValueError):
        # not installed in an ament prefix (the venv's editable install): the source tree
        installed = None
    if installed is not None and (installed / LAYOUT_FILE).is_file():
        return installed / LAYOUT_FILE
    return Path(__file__).resolve().parents[2] / LAYOUT_FILE


class _Series:
    """A bounded series of (t [s], value), one sample per stamp.

    A message stamped as the newest sample is a resend (the plant repeats its first state
    until the controller answers): the first one stays, as the bag analysis reads it. An
    older stamp means the clock went back, a new run: the series starts again.
    """

    def __init__(self, max_points):
        self.t = deque(maxlen=max_points)
        self.value = deque(maxlen=max_points)
        self._last_ns = None

    def add(self, t_ns, value):
        if self._last_ns is not None:
            if t_ns == self._last_ns:
                return
            if t_ns < self._last_ns:
                self.t.clear()
                self.value.clear()
        self._last_ns = t_ns
        self.t.append(t_ns * 1e-9)
        self.value.append(value)

    def arrays(self):
        return np.fromiter(self.t, float, len(self.t)), \
            np.fromiter(self.value, float, len(self.value))


class LiveView:
    """Series of a running graph and their matplotlib figure.

    Parameters
    ----------
    window_s : float
        Simulated time shown [s] (> 0).
    max_points : int
        Samples kept per series.

    Attributes
    ----------
    series : dict
        ``tip``, ``x_d``, ``force``, ``u`` -> series of (t [s], value).
    wall : tuple or None
        ``(position [m], enabled)`` from the newest ``beam_marker``.
    ended : bool
        True once the scenario's end event came.
    decoded : int
        Messages decoded so far.
    refused : int
        Messages that did not decode or do not follow the contract (skipped).
    """

    NAMES = ('tip', 'x_d', 'force', 'u')

    def __init__(self, window_s: float = WINDOW_S, max_points: int = MAX_POINTS) -> None:
        if not window_s > 0:
            raise ValueError(f'window {window_s!r} refused: must be > 0 [s]')
        self.window_s = float(window_s)
        self.series = {name: _Series(max_points) for name in self.NAMES}
        self.wall: tuple[float, bool] | None = None
        self.ended = False
        self.decoded = 0
        self.refused = 0
        self.figure: Any = None
        self._lines: dict[str, Any] = {}

    def ingest(self, frames: Iterable[tuple[str, bytes]]) -> None:
        """Decode ``frames``, ``(topic, CDR bytes)`` in arrival order, into the series.

        ``topic`` is a contract name or a name it is stored or resolved under
        (``/arm1/tip_state``); other topics are skipped.
        """
        for topic, data in frames:
            known = contract_topic(topic)
            if known is None:
                continue
            try:
                self._read(known, data)
            except (contract.ContractError, ValueError, KeyError, IndexError, TypeError):
                self.refused += 1
                continue
            self.decoded += 1

    def _read(self, topic, data):
        if topic is contract.BEAM_MARKER:
            wall = wall_position(data)
            if wall is not None:
                self.wall = wall
            return
        msg = deserialize(data, topic.msgtype)
        if topic is contract.TIP_STATE:
            t_ns, x, _ = contract.read_tip_state(msg)
            self.series['tip'].add(t_ns, x)
        elif topic is contract.DESIRED_TIP:
            t_ns, x_d, _, _ = contract.read_desired_tip(msg)
            self.series['x_d'].add(t_ns, x_d)
        elif topic is contract.CONTACT_WRENCH:
            t_ns, force = contract.read_contact_wrench(msg)
            self.series['force'].add(t_ns, force)
        elif topic is contract.COMMAND:
            t_ns, u = contract.read_command(msg)
            self.series['u'].add(t_ns, u)
        elif topic is contract.SCENARIO_EVENTS:
            _, events = contract.read_events(msg)
            if any(e.get('what') == contract.ScenarioEvent.END for e in events):
                self.ended = True

    def arrays(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """``(t [s], value)`` arrays of series ``name``."""
        return self.series[name].arrays()

    def create_figure(self, figure: Any = None) -> Any:
        """Build (or fill ``figure``, a matplotlib Figure) with the three panels."""
        if figure is None:
            from matplotlib.figure import Figure
            figure = Figure(figsize=(8, 6.5), layout='constrained')
        self.figure = figure
        tip, force, command = figure.subplots(3, 1, sharex=True)
        self._lines = {
            'tip': tip.plot([], [], color='C0', label='tip x')[0],
            'x_d': tip.plot([], [], color='C1', ls='--', label='desired $x_d$')[0],
            'wall': tip.axhline(np.nan, color='0.4', lw=2, label='wall'),
            'force': force.plot([], [], color='C3', label='contact force f')[0],
            'u': command.plot([], [], color='C2', label='hub command u')[0],
        }
        tip.set_ylabel('tip position [m]')
        force.set_ylabel('contact force [N]')
        command.set_ylabel('command u [rad/s$^2$]')
        command.set_xlabel('simulated time [s]')
        for axes in (tip, force, command):
            axes.grid(True, alpha=0.3)
            axes.legend(loc='upper left', fontsize='small')
        self._title = figure.suptitle('flexlink watch: waiting for the graph')
        return figure

    def draw(self) -> None:
        """Put the newest data into the figure's lines and rescale (no rendering)."""
        if self.figure is None:
            self.create_figure()
        t_end = 0.0
        for name in self.NAMES:
            t, value = self.arrays(name)
            self._lines[name].set_data(t, value)
            if t.size:
                t_end = max(t_end, float(t[-1]))
        wall = self._lines['wall']
        if self.wall is not None and self.wall[1]:
            wall.set_ydata([self.wall[0], self.wall[0]])
            wall.set_visible(True)
        else:
            wall.set_visible(False)
        start = max(0.0, t_end - self.window_s)
        for axes in self.figure.axes:
            axes.set_xlim(start, max(start + self.window_s, t_end))
            axes.relim(visible_only=True)
            axes.autoscale_view(scalex=False)
        state = 'run ended' if self.ended else 'live'
        self._title.set_text(f'flexlink watch: simulated {t_end:.3f} s ({state})')

    def save(self, path: str | Path) -> None:
        """Write the figure to ``path`` (PNG) atomically: a reader never sees half a file."""
        path = Path(path)
        tmp = path.with_name(f'.{path.name}.tmp')
        self.figure.savefig(tmp, format='png', dpi=100)
        os.replace(tmp, path)
