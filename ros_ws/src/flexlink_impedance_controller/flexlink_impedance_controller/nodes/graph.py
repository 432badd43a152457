"""Supervision of a running node graph: its processes, its progress, its clean stop.

``flexlink run`` starts plant, controller, scenario and bag recorder either as four processes
(:func:`run_processes`, each what ``ros2 run`` starts) or as four nodes in one executor
(:func:`run_single`). :class:`NodeProcesses` starts node executables and always stops them
(SIGINT, then SIGKILL after a grace period); the tests start their nodes with it too
(``tests/support/rosgraph.py``).
"""

from contextlib import contextmanager
import os
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Any, Iterator, Mapping, Sequence, TYPE_CHECKING

from flexlink_msgs_py.errors import interrupted, note_interrupt

from flexlink_impedance_controller.runs.progress import ProgressLine, Ticker, time_left_text

if TYPE_CHECKING:
    from flexlink_impedance_controller.runs.folder import RunStatus
    from flexlink_impedance_controller.scenario.schema import Scenario

__all__ = ['executable', 'NodeProcesses', 'safe_stop', 'check_stop', 'run_processes',
           'run_single', 'RecordingFailed']


class RecordingFailed(RuntimeError):
    """The recorder could not write the bag (a full disk): the bag is incomplete."""


def executable(name: str) -> str:
    """Path of a flexlink executable: on PATH, else next to this interpreter.

    Raises
    ------
    FileNotFoundError
        When neither holds it.
    """
    from shutil import which
    found = which(name)
    if found is None:
        candidate = Path(sys.executable).parent / name
        if candidate.exists():
            return str(candidate)
        raise FileNotFoundError(f'{name} is not on PATH; run make venv (or source '
                                'install/setup.bash of the colcon workspace)')
    return found


class NodeProcesses:
    """Node executables started as ``ros2 run`` starts them, and stopped however things end.

    Parameters
    ----------
    env : dict, optional
        Environment of the processes (default: this process's, at each start).
    grace_s : float
        Wall time a process has to exit after SIGINT before it is killed [s].
    """

    def __init__(self, env: Mapping[str, str] | None = None, grace_s: float = 30.0) -> None:
        self.env = env
        self.grace_s = grace_s
        self.processes: dict[str, subprocess.Popen[bytes]] = {}
        self._logs: list[Any] = []

    def start(self, exe: str, *ros_args: str, log: Path | None = None, role: str | None = None
              ) -> 'subprocess.Popen[bytes]':
        """Start ``exe`` with ``--ros-args ros_args``; output to ``log`` (a path) or nowhere.

        Returns
        -------
        subprocess.Popen
        """
        command = [executable(exe)]
        if ros_args:
            command += ['--ros-args', *ros_args]
        out: Any = subprocess.DEVNULL
        if log is not None:
            out = open(log, 'wb')
            self._logs.append(out)
        process = subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT,
                                   env=dict(os.environ if self.env is None else self.env))
        self.processes[role or f'{exe}#{len(self.processes)}'] = process
        return process

    def stop(self, order: Sequence[str] | None = None) -> None:
        """SIGINT to every running process (in ``order`` of roles first), then wait; kill
        what is still running after the grace period. Idempotent."""
        roles = list(order or ()) + [r for r in self.processes if r not in (order or ())]
        running = [self.processes[r] for r in roles if r in self.processes]
        for process in running:
            if process.poll() is None:
                process.send_signal(signal.SIGINT)
        for process in running:
            try:
                process.wait(timeout=self.grace_s)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        for log in self._logs:
            log.close()
        self._logs = []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()
        return False


@contextmanager
def safe_stop() -> Iterator[None]:
    """While the graph runs, SIGINT and SIGTERM only set a flag.

    The run loops stop at a safe point (never inside a bag write), stop the nodes and close
    the bag, then raise ``KeyboardInterrupt``. Outside (the analysis), both interrupt at once.
    """
    if interrupted():  # a signal before, whose KeyboardInterrupt a finalizer dropped
        raise KeyboardInterrupt
    _STOP['requested'] = False
    previous = {sig: signal.signal(sig, _request_stop) for sig in (signal.SIGINT,
                                                                   signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if _STOP['requested']:
        raise KeyboardInterrupt


_STOP = {'requested': False}


def _request_stop(signum, frame):
    note_interrupt(signum)
    _STOP['requested'] = True


def check_stop() -> None:
    if _STOP['requested']:
        raise KeyboardInterrupt


class _Progress:
    """Prints simulated and wall time while a run goes on (an rclpy node of its own).

    ``final_ns`` is the stamp of the last step; the recorder has everything once its progress
    reaches it. The simulated time shown is the recorder's progress: from its
    ``recorder_progress`` messages, or, when the recorder runs in this process, read from it
    (``source``), so that the line moves on even while the shared executor is busy with the
    graph's callbacks (:class:`~.progress.Ticker` prints it from a thread of its own).
    """

    def __init__(self, context, duration_s, status=None):
        from rclpy.node import Node
        from flexlink_msgs_py import contract
        from flexlink_msgs_py.ros.qos import qos_profile
        self.node = Node('flexlink_run_monitor', context=context)
        self.duration_s = duration_s
        self.final_ns = int(round(duration_s * 1e9))
        self.sim_ns = 0
        self.recorded_ns = -1
        self.recorded_count = 0
        self.status = status
        #: ``source() -> int or None``: the newest stamp the recorder wrote [ns].
        self.source = None
        self._first = None
        self.line = ProgressLine(self._text)
        self.node.create_subscription(contract.RECORDER_PROGRESS.python_class,
                                      contract.RECORDER_PROGRESS.name, self._on_progress,
                                      qos_profile())

    def _on_progress(self, msg):
        from flexlink_msgs_py import contract
        self.recorded_ns = max(self.recorded_ns, contract.stamp_to_ns(msg.stamp))
        # The recorder's progress is the simulated time shown: it trails the plant by at most
        # sync.recorder_window steps, and watching it costs nothing per step (no /clock).
        self.sim_ns = max(self.sim_ns, self.recorded_ns)
        self.recorded_count = max(self.recorded_count, int(msg.frame_id or 0))

    def _text(self, wall):
        if self.source is not None:
            self.sim_ns = max(self.sim_ns, self.source() or 0)
        sim = self.sim_ns * 1e-9
        if self.status is not None:
            self.status.document['simulated_s'] = sim
        factor = sim / wall if wall > 0 else 0.0
        if self._first is None and sim > 0:
            self._first = (sim, wall)  # the start-up is behind: the rate is measured from here
        first_sim, first_wall = self._first or (sim, wall)
        # (off a terminal the first line after the start-up may be the last one: nothing is left)
        left = '0 s left' if sim >= self.duration_s else \
            time_left_text(sim - first_sim, self.duration_s - first_sim, wall - first_wall)
        return (f'simulated {sim:7.3f} / {self.duration_s:g} s   wall {wall:6.1f} s   '
                f'real-time factor {factor:5.2f}   {left}')

    def show(self, force=False):
        self.line.show(force)


def run_processes(params_file: Path, scenario: 'Scenario', timeout: float, domain_id: int,
                  status: 'RunStatus') -> tuple[int, str, float, bool]:
    """Four processes, each what ``ros2 run`` would start.

    Returns
    -------
    (int, str, float, bool)
        Exit code, how the run ended, wall time [s], and whether the bag was recorded to the
        end (false when the recorder could not write it: flexlink bag repair).
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    folder = params_file.parent
    executables = {'plant': 'plant_node', 'controller': 'controller_node',
                   'recorder': 'bag_recorder', 'scenario': 'scenario_node'}
    nodes = NodeProcesses(env=dict(os.environ, ROS_DOMAIN_ID=str(domain_id)))
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id,
               signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    progress = _Progress(context, scenario.duration_s, status)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(progress.node)
    started = time.monotonic()
    interrupted = False
    recorded = True
    try:
        for role in ('recorder', 'plant', 'controller', 'scenario'):
            nodes.start(executables[role], '--params-file', str(params_file),
                        log=folder / f'{role}.log', role=role)
        processes = nodes.processes
        scenario_process = processes['scenario']
        while scenario_process.poll() is None:
            executor.spin_once(timeout_sec=0.05)
            check_stop()
            progress.show()
            for role, process in processes.items():
                if role != 'scenario' and process.poll() is not None:
                    failed = RecordingFailed if role == 'recorder' else RuntimeError
                    raise failed(f'{role} exited with {process.returncode}; see '
                                 f'{folder / (role + ".log")}')
            if time.monotonic() - started > timeout:
                raise TimeoutError(f'run did not finish within {timeout:g} s wall time')
        code = scenario_process.returncode
        message = _last_line(folder / 'scenario.log') or f'scenario exited with {code}'
        _drain(executor, progress, processes['recorder'], finished=code == 0)
        progress.show(force=True)  # the last line once the recorder has the last step
    except KeyboardInterrupt:
        interrupted = True
        code, message = 130, 'interrupted; the bag is closed and kept'
    except (RuntimeError, TimeoutError) as error:
        code, message = 1, str(error)
        recorded = not isinstance(error, RecordingFailed)
    finally:
        nodes.stop(order=('scenario', 'recorder', 'controller', 'plant'))
        executor.shutdown()
        progress.node.destroy_node()
        rclpy.try_shutdown(context=context)
    if interrupted:
        raise KeyboardInterrupt
    return code, message, time.monotonic() - started, recorded


def _drain(executor, progress, recorder, finished=True, settle=1.0, limit=60.0):
    """Wait until the recorder has written the last step and gone quiet.

    A run that ended early (``finished`` false) has no last step to wait for: quiet is enough.
    """
    deadline = time.monotonic() + limit
    last_count, quiet_since = -1, time.monotonic()
    while time.monotonic() < deadline and recorder.poll() is None:
        executor.spin_once(timeout_sec=0.05)
        if progress.recorded_count != last_count:
            last_count, quiet_since = progress.recorded_count, time.monotonic()
        elif (progress.recorded_ns >= progress.final_ns or not finished) and \
                time.monotonic() - quiet_since > settle:
            return


def _last_line(path):
    try:
        lines = [line for line in Path(path).read_text(errors='replace').splitlines()
                 if line.startswith('scenario: ')]
    except OSError:
        return ''
    return lines[-1][len('scenario: '):] if lines else ''


def run_single(params_file: Path, scenario: 'Scenario', timeout: float, domain_id: int,
               status: 'RunStatus') -> tuple[int, str, float, bool]:
    """All four nodes in one executor in this process (as ros2/examples composed.py).

    Returns what :func:`run_processes` returns.
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.task import Future
    from flexlink_msgs_py.ros.executors import make_executor, wall_timer
    from flexlink_msgs_py.nodes.recorder_node import RecorderNode
    from flexlink_plant.nodes.plant_node import PlantNode
    from flexlink_impedance_controller.nodes.controller_node import ControllerNode
    from flexlink_impedance_controller.nodes.scenario_node import ScenarioNode
    context = rclpy.Context()
    # No rclpy signal handlers: SIGINT raises KeyboardInterrupt here, and the bag is closed
    # in the finally clause below.
    rclpy.init(args=['--ros-args', '--params-file', str(params_file)], context=context,
               domain_id=domain_id,
               signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    executor = make_executor(context)
    progress = _Progress(context, scenario.duration_s, status)
    nodes = [progress.node]
    started = time.monotonic()
    interrupted = False
    recorded = True
    ticker = None
    try:
        recorder = RecorderNode(context=context)
        nodes.append(recorder)
        plant = PlantNode(context=context)
        nodes.append(plant)
        nodes.append(ControllerNode(context=context))
        scenario_node = ScenarioNode(context=context)
        nodes.append(scenario_node)
        for node in nodes:
            executor.add_node(node)
        progress.source = lambda: recorder.writer.newest_stamp_ns  # type: ignore[union-attr]
        ticker = Ticker(progress.line).start()
        code, message = 1, 'not finished'
        # The executor dispatches in its own loop until a steady timer ticks (50 ms): with
        # messages always queued, spin_until_future_complete's own timeout never ends the
        # spin, and the timeout, a signal or the end would not be seen.
        tick = [Future()]

        def on_tick():
            tick[0].set_result(True)
        wall_timer(progress.node, 0.05, on_tick)
        while scenario_node.exit_code is None:
            try:
                tick[0] = Future()
                executor.spin_until_future_complete(tick[0], timeout_sec=0.1)
            except ExternalShutdownException:
                if not recorder.write_error:
                    raise KeyboardInterrupt from None
            check_stop()
            progress.show()
            if recorder.write_error:
                raise RecordingFailed(f'the bag cannot be written ({recorder.write_error}); '
                                      'the closed files are kept: flexlink bag repair')
            if time.monotonic() - started > timeout:
                raise TimeoutError(f'run did not finish within {timeout:g} s wall time')
        ticker.stop()
        code, message = scenario_node.exit_code, scenario_node.end_reason
        scenario_node.flush()
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and \
                (recorder.writer.newest_stamp_ns or -1) < plant.plant.time_ns:
            executor.spin_once(timeout_sec=0.01)
        for _ in range(200):
            executor.spin_once(timeout_sec=0.0)
        progress.show(force=True)  # the last line once the recorder has the last step
    except (TimeoutError, RuntimeError) as error:
        code, message = 1, str(error)
        recorded = not isinstance(error, RecordingFailed)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if ticker is not None:
            ticker.stop()
        for node in nodes:
            if hasattr(node, 'close_bag'):
                node.close_bag()
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
    if interrupted:
        raise KeyboardInterrupt
    return code, message, time.monotonic() - started, recorded
