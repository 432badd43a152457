"""CPU time of a command's node processes, read from ``/proc`` while it runs (bench helper).

:func:`run_sampled` starts a command (``flexlink run ...``) and polls ``/proc`` every
``poll_s`` for its descendant processes, keeping a time series of each node executable's
cumulative CPU time (user + system, as ``/proc/<pid>/stat`` counts it). :meth:`CpuSeries.between`
interpolates the CPU each role spent between two instants of wall time (the benches take the
first and the last recorded ``/clock`` message: the stepping phase, start-up and shutdown
excluded).
"""

import bisect
import os
from pathlib import Path
import subprocess
import threading
import time

__all__ = ['ROLES', 'SUPERVISOR', 'CpuSeries', 'run_sampled', 'load_average', 'machine_busy_s']

#: Node executables of the graph, by role.
ROLES = {'plant': 'plant_node', 'controller': 'controller_node', 'scenario': 'scenario_node',
         'recorder': 'bag_recorder'}

#: The command itself (``flexlink run``: its monitor, or the whole graph in one process).
SUPERVISOR = 'supervisor'

_TICK = os.sysconf('SC_CLK_TCK')


def load_average():
    """The 1, 5 and 15 minute load averages of ``/proc/loadavg`` as text."""
    return ' '.join(Path('/proc/loadavg').read_text().split()[:3])


def machine_busy_s():
    """CPU time all cores have spent busy since boot [s] (``/proc/stat``, idle and iowait
    excluded)."""
    fields = Path('/proc/stat').read_text().splitlines()[0].split()[1:]
    values = [int(v) for v in fields[:8]]
    return (sum(values) - values[3] - values[4]) / _TICK


def _stat_fields(pid):
    try:
        stat = Path(f'/proc/{pid}/stat').read_text()
    except OSError:
        return None
    return stat[stat.rindex(')') + 2:].split()


def _parents():
    """pid -> parent pid of every process."""
    parents = {}
    for entry in Path('/proc').iterdir():
        if entry.name.isdigit():
            fields = _stat_fields(entry.name)
            if fields is not None:
                parents[int(entry.name)] = int(fields[1])
    return parents


def _role(pid):
    try:
        words = Path(f'/proc/{pid}/cmdline').read_bytes().split(b'\0')
    except OSError:
        return None
    for word in words[:3]:
        name = os.path.basename(word.decode(errors='replace'))
        for role, exe in ROLES.items():
            if name == exe:
                return role
    return None


def _switches(pid):
    """Voluntary context switches of a process (its threads' sleeps: wake-ups)."""
    total = 0
    try:
        for task in Path(f'/proc/{pid}/task').iterdir():
            for line in (task / 'status').read_text().splitlines():
                if line.startswith('voluntary_ctxt_switches'):
                    total += int(line.split()[1])
    except OSError:
        return None
    return total


class CpuSeries:
    """Cumulative CPU time [s] and wake-ups of each role against wall time (``time.time()``)."""

    def __init__(self):
        self.samples = {}  # pid -> (role, [wall times], [cpu times], [wake-ups])
        self.machine = ([], [])  # wall times, busy CPU of the whole machine [s]

    def add(self, pid, role, wall, cpu, wakeups):
        entry = self.samples.setdefault(pid, (role, [], [], []))
        entry[1].append(wall)
        entry[2].append(cpu)
        entry[3].append(wakeups)

    @staticmethod
    def _at(walls, cpus, t):
        i = bisect.bisect_left(walls, t)
        if i == 0:
            return cpus[0]
        if i == len(walls):
            return cpus[-1]
        w0, w1 = walls[i - 1], walls[i]
        return cpus[i - 1] + (cpus[i] - cpus[i - 1]) * (t - w0) / (w1 - w0)

    def between(self, t0, t1, wakeups=False):
        """CPU [s] each role spent between wall times ``t0`` and ``t1`` [s], and ``total``;
        with ``wakeups``, the voluntary context switches of all its threads instead."""
        cpu = dict.fromkeys(list(ROLES) + [SUPERVISOR], 0.0)
        for role, walls, cpus, switches in self.samples.values():
            series = switches if wakeups else cpus
            cpu[role] += self._at(walls, series, t1) - self._at(walls, series, t0)
        cpu['total'] = sum(cpu[role] for role in ROLES)
        return cpu

    def others_cores(self, t0, t1):
        """Cores the machine's other processes kept busy between ``t0`` and ``t1`` on average:
        the whole machine's busy CPU minus the graph's node processes, over the wall time."""
        walls, busy = self.machine
        if t1 <= t0 or len(walls) < 2:
            return float('nan')
        machine = self._at(walls, busy, t1) - self._at(walls, busy, t0)
        ours = self.between(t0, t1)
        return max(machine - ours['total'] - ours[SUPERVISOR], 0.0) / (t1 - t0)


def run_sampled(command, poll_s=0.05, env=None):
    """Run ``command`` while sampling its node processes' CPU time.

    Returns
    -------
    (subprocess.CompletedProcess, CpuSeries)
        The output (stdout and stderr together) and the CPU time series.
    """
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                               env=env)
    output = []
    reader = threading.Thread(target=lambda: output.append(process.stdout.read()))
    reader.start()
    series = CpuSeries()
    roles = {}
    while process.poll() is None:
        series.machine[0].append(time.time())
        series.machine[1].append(machine_busy_s())
        family, grew = {process.pid}, True
        parents = _parents()
        while grew:
            grew = False
            for pid, parent in parents.items():
                if parent in family and pid not in family:
                    family.add(pid)
                    grew = True
        for pid in family:
            if pid not in roles:
                roles[pid] = SUPERVISOR if pid == process.pid else _role(pid)
            fields = _stat_fields(pid) if roles[pid] else None
            switches = _switches(pid) if fields is not None else None
            if switches is not None:
                series.add(pid, roles[pid], time.time(),
                           (int(fields[11]) + int(fields[12])) / _TICK, switches)
        time.sleep(poll_s)
    reader.join()
    text = b''.join(output).decode(errors='replace')
    return subprocess.CompletedProcess(command, process.returncode, text, ''), series
