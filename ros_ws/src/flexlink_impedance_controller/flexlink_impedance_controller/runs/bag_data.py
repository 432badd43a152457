"""From a recorded bag to :class:`~flexlink_impedance_controller.runs.data.RunData` (no rclpy).

The bag is read with rosbags (:func:`flexlink_msgs_py.bag.io.read_bag`), independently of the
nodes' memory, and decoded with the contract's ``read_*`` functions. States are put on the
plant step grid by their header stamp; a state the plant sent again (same stamp) is counted
once, and a command, ``desired_tip`` or ``controller_state`` is attached to the state whose
stamp it carries.
"""

import math
from pathlib import Path
from typing import Any, Callable

import numpy as np

from flexlink_msgs_py import contract
from flexlink_msgs_py.bag import io as bag
from flexlink_msgs_py.yamlfile import parse_yaml

from flexlink_impedance_controller.runs.data import RunData
from flexlink_impedance_controller.runs.units import UNITS

__all__ = ['run_from_bag', 'topic_tables']


def _by_stamp(messages, reader):
    table = {}
    for _, msg in messages:
        decoded = reader(msg)
        table.setdefault(decoded[0], decoded)
    return table


def _step_gaps(stamps) -> list:
    """Time ranges whose plant steps are missing from ``stamps`` (sorted, ns).

    The step is the median spacing; a gap is an open interval between two stamps more than
    one step apart, or from 0 to a first stamp after 0.

    Returns
    -------
    list of (float, float)
        ``(after_s, before_s)``: the last stamp before and the first after the gap [s].
    """
    if len(stamps) < 2:
        return []
    spacing = np.diff(np.asarray(stamps, dtype=np.int64))
    # numpy's stubs pick median's timedelta64 overload for an int64 array (a float here)
    step = int(np.median(spacing))  # type: ignore[arg-type]
    gaps = [(0, stamps[0])] if stamps[0] > 0 else []
    gaps += [(stamps[i], stamps[i + 1]) for i in np.flatnonzero(spacing > step)]
    return [(start / 1e9, end / 1e9) for start, end in gaps]


def _scenario_of(path, text):
    """The scenario document the recorder stored in the bag (parsed as a scenario file is;
    checked against the schema where the analysis needs it, :meth:`RunData.scenario`)."""
    source = f'{Path(path) / "metadata.yaml"}: custom_data scenario_yaml'
    return parse_yaml(text, source, 'the scenario', bag.BagError)


def run_from_bag(path: str | Path, progress: Callable[[int, int], object] | None = None
                 ) -> RunData:
    """Read a flexlink bag into a :class:`RunData`.

    Parameters
    ----------
    path : str or path-like
        Bag directory.
    progress : callable, optional
        ``progress(read, total)`` while the messages are read (:func:`bag.read_bag`).

    Returns
    -------
    RunData
        On the stamps present in all four state topics; ``metadata`` holds the bag's custom
        data (scenario file and contents) and per-topic message counts.

    Raises
    ------
    ValueError
        When the bag has no complete plant step.
    """
    topics = bag.read_bag(path, progress=progress)
    joint = _by_stamp(topics.get(contract.JOINT_STATES.name, []), contract.read_joint_states)
    modal = _by_stamp(topics.get(contract.MODAL_STATES.name, []), contract.read_modal_states)
    tip = _by_stamp(topics.get(contract.TIP_STATE.name, []), contract.read_tip_state)
    wrench = _by_stamp(topics.get(contract.CONTACT_WRENCH.name, []),
                       contract.read_contact_wrench)
    command = _by_stamp(topics.get(contract.COMMAND.name, []), contract.read_command)
    desired = _by_stamp(topics.get(contract.DESIRED_TIP.name, []), contract.read_desired_tip)
    state = _by_stamp(topics.get(contract.CONTROLLER_STATE.name, []),
                      contract.read_controller_state)
    stamps = sorted(set(joint) & set(modal) & set(tip) & set(wrench))
    if len(stamps) < 2:
        raise bag.BagError(f'{path}: bag holds {len(stamps)} complete plant steps; at least 2 '
                           'are needed')
    n_modes = len(modal[stamps[0]][1])

    def column(table, index, default=np.nan):
        return np.array([table[t][index] if t in table else default for t in stamps],
                        dtype=float)

    def controller(field):
        return np.array([state[t][1][field] if t in state else np.nan for t in stamps])

    events = []
    for _, msg in topics.get(contract.SCENARIO_EVENTS.name, []):
        _, statuses = contract.read_events(msg)
        for event in statuses:
            events.append({'time_s': float(event.get('time_s', 'nan')),
                           'what': event.get('what', event['name']),
                           'accepted': event.get('accepted') == 'true',
                           'reason': event.get('reason', event['message'])})
    faults: list = []
    for _, msg in topics.get(contract.PLANT_FAULTS.name, []):
        t_ns, statuses = contract.read_events(msg)
        faults.extend(dict(event, time_s=t_ns * 1e-9) for event in statuses)
    custom = bag.bag_custom_data(path)
    gaps = _step_gaps(stamps)
    metadata: dict = {'engine': 'ros', 'bag': str(path), 'custom_data': custom,
                      'counts': {name: len(messages) for name, messages in topics.items()},
                      'faults': faults, 'gaps': gaps}
    if custom.get('scenario_yaml'):
        metadata['scenario'] = _scenario_of(path, custom['scenario_yaml'])
    # The tail: the run reached its end event (or else the plant's stop, or else its
    # duration); a bag whose last state is before it has lost its last steps, one or more
    # (the plant publishes the state of the end instant, stamped with it).
    end = next((e['time_s'] for e in events if e['what'] == contract.ScenarioEvent.END),
               None)
    if end is None:
        end = next((f['time_s'] for f in faults
                    if f.get('name') == contract.PlantEvent.DIVERGED.value), None)
    if end is None and isinstance(metadata.get('scenario'), dict):
        end = metadata['scenario'].get('duration')
    if isinstance(end, (int, float)) and not isinstance(end, bool) and math.isfinite(end) \
            and stamps[-1] < round(end * 1e9):
        gaps.append((stamps[-1] / 1e9, float(end)))
    if custom.get('scenario_duration_s'):
        try:
            metadata['duration_override_s'] = float(custom['scenario_duration_s'])
        except ValueError:
            raise bag.BagError(f'{Path(path) / "metadata.yaml"}: custom_data '
                               f'scenario_duration_s = {custom["scenario_duration_s"]!r} is not '
                               'a number of seconds') from None
    q = np.array([modal[t][1] for t in stamps], dtype=float).reshape(len(stamps), n_modes)
    q_dot = np.array([modal[t][2] for t in stamps], dtype=float).reshape(len(stamps), n_modes)
    return RunData(
        t=np.array(stamps, dtype=float) * 1e-9, theta=column(joint, 1),
        theta_dot=column(joint, 2), tau=column(joint, 3), q=q, q_dot=q_dot,
        x=column(tip, 1), x_dot=column(tip, 2), force=column(wrench, 1),
        u=column(command, 1), x_d=column(desired, 1), s=controller('s'),
        eta=controller('eta'), impedance_error=controller('impedance_error'), events=events,
        metadata=metadata)


def _header(name):
    """``name [unit]`` for a CSV header (``q_1 [m kg^0.5]`` for the 2-D ``q``)."""
    unit = UNITS.get(name)
    return f'{name} [{unit}]' if unit else name


def topic_tables(path: str | Path) -> dict[str, dict[str, np.ndarray]]:
    """Every topic of a bag as a column table (for ``flexlink analyze --csv``).

    Returns
    -------
    dict
        table name -> dict column header -> 1-D array (2-D for ``q``, ``q_dot``).
        ``log_time [ns]`` is the recording time and ``stamp [ns]`` the header stamp, both
        integer nanoseconds; every other header carries its unit (``x [m]``).
    """
    topics = bag.read_bag(path)
    readers = {
        contract.JOINT_STATES.name: (contract.read_joint_states, ('theta', 'theta_dot', 'tau')),
        contract.TIP_STATE.name: (contract.read_tip_state, ('x', 'x_dot')),
        contract.CONTACT_WRENCH.name: (contract.read_contact_wrench, ('force',)),
        contract.COMMAND.name: (contract.read_command, ('u',)),
        contract.DESIRED_TIP.name: (contract.read_desired_tip, ('x_d', 'x_d_dot', 'x_d_ddot')),
    }
    tables = {}

    def stamped(messages, decoded):
        return {'log_time [ns]': np.array([t for t, _ in messages], dtype=np.int64),
                'stamp [ns]': np.array([d[0] for d in decoded], dtype=np.int64)}

    for name, (reader, columns) in readers.items():
        messages = topics.get(name, [])
        if not messages:
            continue
        decoded: list[Any] = [reader(msg) for _, msg in messages]
        table = stamped(messages, decoded)
        for i, column in enumerate(columns):
            table[_header(column)] = np.array([d[i + 1] for d in decoded], dtype=float)
        tables[name] = table
    modal = topics.get(contract.MODAL_STATES.name, [])
    if modal:
        decoded = [contract.read_modal_states(msg) for _, msg in modal]
        table = stamped(modal, decoded)
        table[_header('q')] = np.array([d[1] for d in decoded], dtype=float)
        table[_header('q_dot')] = np.array([d[2] for d in decoded], dtype=float)
        tables[contract.MODAL_STATES.name] = table
    state = topics.get(contract.CONTROLLER_STATE.name, [])
    if state:
        decoded = [contract.read_controller_state(msg) for _, msg in state]
        table = stamped(state, decoded)
        for field in contract.CONTROLLER_STATE_FIELDS:
            table[_header(field)] = np.array([d[1][field] for d in decoded], dtype=float)
        tables[contract.CONTROLLER_STATE.name] = table
    clock = topics.get(contract.CLOCK.name, [])
    if clock:
        tables['clock'] = {
            'log_time [ns]': np.array([t for t, _ in clock], dtype=np.int64),
            'clock [ns]': np.array([contract.stamp_to_ns(m.clock) for _, m in clock],
                                   dtype=np.int64)}
    return tables
